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
# Real gravity (the default) and the hardware as built where it matters (issue 16,
# docs/ring-weight.md): rubber-band joints with a 2 N preload (closed-joint contact
# 2 N / 0.1 mm), the servo's stall torque as a tension limit (TGY-1370A 0.8 kg cm / 3.15 mm
# spool = 24.9 N), module masses estimated from the parts (config.as_built_masses: passive
# 19.0 g; motor modules + servo and mount 25.5 g; battery module 24 39.0 g, controller module 28
# 24.0 g: their places are not in the paper); solid-tetrahedron collision (open frames:
# ring-hardware, which everts the same). It everts every cycle; with a preload of 1 N or plain
# joints (joint_preload 0) the ring sags and the gait stalls at real gravity.
name: ring31
description: 31-module prestressed ring with five tendon pairs taken from its eversion path (trussbot derive-gait)
experiment: ring
truss:
  builder: ring
  modules: 31
  side: 0.0575
mass:
  module: 0.0190          # passive, as built
  overrides: {8: 0.0255, 19: 0.0255, 3: 0.0255, 12: 0.0255, 7: 0.0255, 16: 0.0255, 0: 0.0255, 11: 0.0255, 4: 0.0255, 15: 0.0255, 24: 0.0390, 28: 0.0240}
params:
  gravity: 9.81            # m/s^2
  tendon_speed: 0.1       # m/s: see the header
  joint_preload: 2.0       # N: the band's tension with the joint closed (estimate)
  joint_closure: 1.0e-4    # m
  tendon_max_tension: 24.9 # N: TGY-1370A stall torque / spool radius
  newton_max_iter: 60      # the 1 g gait's slowest steps take up to 40 iterations
  friction_stick: every_move  # stick branch in every Newton move: 18 % fewer iterations here (docs/simulator.md, step 4)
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
