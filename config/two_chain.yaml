# The paper's 2-DoF truss (Section V-B, Fig. 7): two 5-module chains joined at two points,
# i.e. a 10-module chain without the joint (4,v2)-(5,v1); modules 4 and 5 keep a free corner.
# One tendon per chain, on the corner pair whose length grows fastest along that chain's
# four-bar mode: contracting it shortens the chain (smaller four-bar angle, smaller rise).
name: two-chain
description: 2-DoF truss, two decoupled 5-module chains with one tendon each
experiment: two-chain
truss:
  builder: two-chain
  side: 0.0575
  modules_per_turn: 14
mass:
  module: 0.025
  overrides: {0: 0.037, 9: 0.037, 4: 0.045}   # motor modules, battery module
tendons:
  - {name: left, a: [0, 2], b: [4, 2], min_length: 0.010, max_length: 0.150}
  - {name: right, a: [9, 1], b: [5, 1], min_length: 0.010, max_length: 0.150}
