# The paper's 31-module ring (Section V-C, Fig. 4, 8-9): five tendon pairs actuated in sequence,
# each pair releasing as the next contracts. The ring is the prestressed 3-lobed ring
# (docs/ring-gait.md); its tendons were taken from its eversion path by the procedure of
# `trussbot derive-gait` (trussbot_core/gait_design.py): the ring driven inside out by a uniform
# couple with gravity, ground and friction on; per fifth of the turn the two corner pairs that
# shorten most and steadily, on two sides of the triangle, one spool per motor module (ten:
# 15, 3, 8, 27, 7, 25, 23, 9, 19, 6); contracted = the length at the end of the fifth,
# released = the longest along the path + 10 mm. Spool end = 'a'. Lengths in m.
# Every change of a commanded length is ramped over 40 of a phase's 48 steps. The cap on the
# winding speed is 0.1 m/s here, not the servo's 0.041 m/s: the simulated phase lasts 2.4 s,
# the hardware's 34 s (170 s per cycle); at 0.041 m/s a servo pays out 99 mm in 2.4 s, less than
# the longest release (160 mm), and a tendon still paying out holds the ring back.
# Real gravity (the default): the ring sags and the gait stalls (docs/ring-weight.md).
name: ring31
description: 31-module prestressed ring with five tendon pairs taken from its eversion path
experiment: ring
truss:
  builder: ring
  modules: 31
  side: 0.0575
mass:
  module: 0.025
params:
  gravity: 9.81            # m/s^2
  tendon_speed: 0.1       # m/s: see the header
tendons:
  - {name: pair1_a, a: [15, 0], b: [20, 2], min_length: 0.005, max_length: 0.3}
  - {name: pair1_b, a: [3, 1], b: [29, 3], min_length: 0.005, max_length: 0.3}
  - {name: pair2_a, a: [8, 2], b: [15, 2], min_length: 0.005, max_length: 0.3}
  - {name: pair2_b, a: [27, 0], b: [30, 1], min_length: 0.005, max_length: 0.3}
  - {name: pair3_a, a: [7, 1], b: [10, 3], min_length: 0.005, max_length: 0.3}
  - {name: pair3_b, a: [25, 3], b: [28, 0], min_length: 0.005, max_length: 0.3}
  - {name: pair4_a, a: [23, 0], b: [30, 1], min_length: 0.005, max_length: 0.3}
  - {name: pair4_b, a: [9, 0], b: [10, 0], min_length: 0.005, max_length: 0.3}
  - {name: pair5_a, a: [19, 0], b: [25, 0], min_length: 0.005, max_length: 0.3}
  - {name: pair5_b, a: [6, 3], b: [9, 0], min_length: 0.005, max_length: 0.3}
gait:
  steps_per_phase: 48
  ramp_steps: 40
  phases:
    - [pair1_a, pair1_b]
    - [pair2_a, pair2_b]
    - [pair3_a, pair3_b]
    - [pair4_a, pair4_b]
    - [pair5_a, pair5_b]
  contracted: {pair1_a: 0.0892, pair1_b: 0.0702, pair2_a: 0.0866, pair2_b: 0.0695, pair3_a: 0.0957, pair3_b: 0.0915, pair4_a: 0.0617, pair4_b: 0.0873, pair5_a: 0.0919, pair5_b: 0.0932}
  released: {pair1_a: 0.1910, pair1_b: 0.1215, pair2_a: 0.2090, pair2_b: 0.1203, pair3_a: 0.1495, pair3_b: 0.1114, pair4_a: 0.2217, pair4_b: 0.1114, pair5_a: 0.1758, pair5_b: 0.1113}
