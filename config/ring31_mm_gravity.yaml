# The paper's 31-module ring (Section V-C, Fig. 4, 8-9): five tendon pairs actuated in sequence,
# each pair releasing as the next contracts. The ring is the prestressed 3-lobed ring
# (docs/ring-gait.md). Its tendons were taken from its eversion path by
#   trussbot derive-gait ring --gravity 0.00981 -o FILE
# (trussbot_core/gait_design.py): the ring driven inside out by a uniform couple of 0.03 N m per
# module (ground, friction, self-collision on; 465 steps for 360.4 deg); per fifth of the turn
# the two joint pairs that shorten most and steadily, on two sides of the ring's triangle, each
# with its spool on its own motor module (ten: 8, 19, 3, 12, 7, 16, 0, 11, 4, 15); contracted = the length at
# the end of its fifth, released = the longest along the path + 10 mm. Spool end = 'a'. Lengths m.
# Every change of a commanded length is ramped over 40 of a phase's 48 steps. The winding speed
# cap is 0.1 m/s, not the servo's 0.041 m/s: the simulated phase lasts 2.4 s, the hardware's
# 34 s (170 s per cycle); at 0.041 m/s a servo pays out 99 mm in 2.4 s, less than the longest
# change here (~150 mm), and a tendon still paying out holds the ring back.
# This variant: the paper's own model (plain joint springs, no servo torque limit, 25 g modules)
# at gravity 9.81 mm/s^2, the paper's g = 9.81 read in its own length unit (mm), i.e. 1/1000 of
# real gravity: the reading under which the paper's 360 deg per cycle is reproduced
# (docs/ring-weight.md). Named configuration: ring-mm-gravity. The default ring (ring31.yaml)
# is real gravity with the hardware's preloaded joints, servo torque and masses.
name: ring31-mm-gravity
description: 31-module prestressed ring with five tendon pairs taken from its eversion path (trussbot derive-gait)
experiment: ring
truss:
  builder: ring
  modules: 31
  side: 0.0575
mass:
  module: 0.025
params:
  gravity: 0.00981         # m/s^2 = 9.81 mm/s^2
  tendon_speed: 0.1       # m/s: see the header
  friction_stick: every_move  # as ring31.yaml: fewer iterations on the rings (docs/simulator.md, step 4)
  chord_moves: 3           # moves with the last step's factorization first (docs/simulator.md, step 0)
tendons:
  - {name: pair1_a, a: [8, 3], b: [19, 3], min_length: 0.005, max_length: 0.3}
  - {name: pair1_b, a: [19, 3], b: [30, 3], min_length: 0.005, max_length: 0.3}
  - {name: pair2_a, a: [3, 3], b: [23, 3], min_length: 0.005, max_length: 0.3}
  - {name: pair2_b, a: [12, 3], b: [23, 3], min_length: 0.005, max_length: 0.3}
  - {name: pair3_a, a: [7, 3], b: [27, 3], min_length: 0.005, max_length: 0.3}
  - {name: pair3_b, a: [16, 3], b: [27, 3], min_length: 0.005, max_length: 0.3}
  - {name: pair4_a, a: [0, 3], b: [11, 3], min_length: 0.005, max_length: 0.3}
  - {name: pair4_b, a: [11, 3], b: [22, 3], min_length: 0.005, max_length: 0.3}
  - {name: pair5_a, a: [4, 3], b: [15, 3], min_length: 0.005, max_length: 0.3}
  - {name: pair5_b, a: [15, 3], b: [26, 3], min_length: 0.005, max_length: 0.3}
gait:
  steps_per_phase: 48
  ramp_steps: 40
  phases:
    - [pair1_a, pair1_b]
    - [pair2_a, pair2_b]
    - [pair3_a, pair3_b]
    - [pair4_a, pair4_b]
    - [pair5_a, pair5_b]
  contracted: {pair1_a: 0.0978, pair1_b: 0.1132, pair2_a: 0.1095, pair2_b: 0.0955, pair3_a: 0.1060, pair3_b: 0.0936, pair4_a: 0.1028, pair4_b: 0.1208, pair5_a: 0.1000, pair5_b: 0.1166}
  released: {pair1_a: 0.2789, pair1_b: 0.2789, pair2_a: 0.2789, pair2_b: 0.2789, pair3_a: 0.2789, pair3_b: 0.2789, pair4_a: 0.2789, pair4_b: 0.2789, pair5_a: 0.2789, pair5_b: 0.2789}
