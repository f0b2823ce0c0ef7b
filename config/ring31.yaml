# The paper's 31-module ring (Section V-C, Fig. 4, 8-9): five tendon pairs actuated in sequence,
# each pair releasing as the next contracts. The paper does not give the attachment points;
# this layout is provisional (from notes/ring-eversion-and-units.md) and is being re-derived
# for this project's prestressed ring with the simulator (see docs/ring-gait.md).
name: ring31
description: 31-module prestressed ring with five tendon pairs
experiment: ring
truss:
  builder: ring
  modules: 31
  side: 0.0575
mass:
  module: 0.025
tendons:
  - {name: pair1_a, a: [7, 3], b: [13, 2], min_length: 0.02, max_length: 0.25}
  - {name: pair1_b, a: [3, 3], b: [29, 2], min_length: 0.02, max_length: 0.25}
  - {name: pair2_a, a: [11, 3], b: [17, 2], min_length: 0.02, max_length: 0.25}
  - {name: pair2_b, a: [0, 0], b: [24, 2], min_length: 0.02, max_length: 0.25}
  - {name: pair3_a, a: [1, 2], b: [26, 3], min_length: 0.02, max_length: 0.25}
  - {name: pair3_b, a: [15, 3], b: [21, 2], min_length: 0.02, max_length: 0.25}
  - {name: pair4_a, a: [30, 3], b: [6, 1], min_length: 0.02, max_length: 0.25}
  - {name: pair4_b, a: [19, 3], b: [25, 2], min_length: 0.02, max_length: 0.25}
  - {name: pair5_a, a: [5, 0], b: [10, 1], min_length: 0.02, max_length: 0.25}
  - {name: pair5_b, a: [30, 3], b: [26, 1], min_length: 0.02, max_length: 0.25}
gait:
  steps_per_phase: 48       # 5 phases x 48 = 240 steps per cycle; 1200 steps = 5 cycles
  phases:
    - [pair1_a, pair1_b]
    - [pair2_a, pair2_b]
    - [pair3_a, pair3_b]
    - [pair4_a, pair4_b]
    - [pair5_a, pair5_b]
  contracted: {pair1_a: 0.09, pair1_b: 0.05, pair2_a: 0.08, pair2_b: 0.06, pair3_a: 0.08, pair3_b: 0.07, pair4_a: 0.05, pair4_b: 0.05, pair5_a: 0.06, pair5_b: 0.05}
  released: {pair1_a: 0.25, pair1_b: 0.25, pair2_a: 0.25, pair2_b: 0.25, pair3_a: 0.25, pair3_b: 0.25, pair4_a: 0.25, pair4_b: 0.25, pair5_a: 0.25, pair5_b: 0.25}
