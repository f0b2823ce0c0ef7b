# The paper's 1-DoF gripper (Section V-A, Fig. 5-6): an 8-module chain with two antagonistic
# tendons. Attachment corners were chosen with the model: along the chain's four-bar mode the
# pair (1,v1)-(6,v2) changes length most (short, inside: contracting it closes the gripper) and
# (1,v2)-(6,v1) most in the opposite sense (long, outside: contracting it opens the gripper).
# Module 1 carries both motors.
name: gripper
description: 8-module chain gripper with an opening and a closing tendon
experiment: gripper
truss:
  builder: chain
  modules: 8
  side: 0.0575            # m
  modules_per_turn: 14
mass:
  module: 0.025           # kg
  overrides: {1: 0.037, 2: 0.037}   # a servo + mount each
tendons:
  - {name: close, a: [1, 1], b: [6, 2], min_length: 0.020, max_length: 0.150}
  - {name: open, a: [2, 3], b: [5, 0], min_length: 0.040, max_length: 0.200}
params:
  ground: false           # hangs in the camera plane; gravity acts along -z
  gravity: 0.0
