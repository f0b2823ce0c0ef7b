# The 31-module ring with the gait of ring31.yaml (trussbot derive-gait; see that file), real
# gravity, and the hardware as built (issue 16, docs/ring-weight.md): module masses estimated
# from the parts (trussbot_core.config.as_built_masses: passive 19.0 g = six 1/8" x 1-3/8"
# steel bars 13.0 g + four PLA corners 6.0 g; motor modules + TGY-1370A 3.5 g + mount 3 g;
# one battery module + 20 g; one controller module + Teensy 3.2 and mount 5 g; which modules
# carry the battery and the Teensy is not in the paper: modules 24 and 28 here);
# rubber-band joints with a preload of 2 N (the band's 140 N/m stretched ~15 mm when the joint
# is closed: an estimate), closed-joint contact 2 N / 0.1 mm; the servo's stall torque as a
# tension limit (0.8 kg cm / 3.15 mm = 24.9 N); open-frame modules (capsules of the 1/8" bars
# and of the corners' sockets). Named configuration: ring-hardware.
name: ring31-hardware
description: the 31-module ring and its gait with the hardware as built (masses, band joints, servo torque, open frames)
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
  tendon_speed: 0.1       # m/s: see ring31.yaml
  joint_preload: 2.0       # N
  joint_closure: 1.0e-4    # m
  tendon_max_tension: 24.9 # N: TGY-1370A stall torque / spool radius
  collision_shape: frame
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
