# The paper's 2-DoF truss (Section V-B, Fig. 7): two 5-module chains joined at two points,
# i.e. a 10-module chain without the joint (4,v2)-(5,v1); modules 4 and 5 keep a free corner.
# One tendon per chain, (0,v3)-(3,v0) and its mirror (9,v0)-(6,v3), inside each chain and away
# from the junction modules 4 and 5. A first choice, the pair whose length grows fastest along
# each chain's four-bar mode ((0,v2)-(4,v2), (9,v1)-(5,v1)), ended on the junction modules and
# coupled the chains in simulation (right phase: right 9.6 %, left 14.8 %); this layout keeps
# them decoupled as in the paper's hardware (docs/experiments.md).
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
  - {name: left, a: [0, 3], b: [3, 0], min_length: 0.010, max_length: 0.150}
  - {name: right, a: [9, 0], b: [6, 3], min_length: 0.010, max_length: 0.150}
