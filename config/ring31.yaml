# The paper's 31-module ring (Section V-C, Fig. 4, 8-9): five tendon pairs actuated in sequence,
# each pair releasing as the next contracts. The ring is the notes' ring (config.RING_STARTS[0]:
# energy 3.69e-4 at s = 1, three lobes, an exact eversion mechanism). Layout found by
# tools/ring_layout_search.py (stage 1: greedy per phase in the full simulator; stage 2:
# hill-climbing on cycles 2-3, run with self-collision off; stage 3: contracted = 0.65 x
# phase-start distance, iterated to a fixed point); released = 1.1 x the longest each tendon
# gets in 5 cycles + 5 mm. See docs/ring-gait.md.
# Each tendon's spool end (a) is on its own module: ten distinct motor modules. 'b' = the far
# end (three tendons tie off at corner (26, v3)). Lengths in m.
# Everything on (gravity, ground, friction, self-collision: the defaults). 5 cycles:
#   module mean -30.3, -1.4, -0.7, -0.0, -0.1 deg per cycle
#   tracked edge (module 0, v0-v1) -8.0, -3.4, -2.0, -1.7, -1.9 deg per cycle
#   centroid drift 5.0 mm, net rotation 4.1 deg.
# The paper reports 360 deg per cycle: not reached. The gait opens the joints, modules that
# share no joint touch, and the contact locks the eversion (docs/ring-gait.md).
name: ring31
description: 31-module prestressed ring with five tendon pairs (layout from tools/ring_layout_search.py)
experiment: ring
truss:
  builder: ring
  modules: 31
  side: 0.0575
mass:
  module: 0.025
tendons:
  - {name: pair1_a, a: [2, 3], b: [6, 2], min_length: 0.005, max_length: 0.3}
  - {name: pair1_b, a: [4, 3], b: [28, 3], min_length: 0.005, max_length: 0.3}
  - {name: pair2_a, a: [21, 0], b: [26, 3], min_length: 0.005, max_length: 0.3}
  - {name: pair2_b, a: [11, 2], b: [13, 2], min_length: 0.005, max_length: 0.3}
  - {name: pair3_a, a: [17, 3], b: [8, 3], min_length: 0.005, max_length: 0.3}
  - {name: pair3_b, a: [23, 2], b: [25, 2], min_length: 0.005, max_length: 0.3}
  - {name: pair4_a, a: [5, 2], b: [26, 3], min_length: 0.005, max_length: 0.3}
  - {name: pair4_b, a: [8, 3], b: [15, 2], min_length: 0.005, max_length: 0.3}
  - {name: pair5_a, a: [19, 2], b: [26, 3], min_length: 0.005, max_length: 0.3}
  - {name: pair5_b, a: [3, 2], b: [29, 3], min_length: 0.005, max_length: 0.3}
gait:
  steps_per_phase: 48
  phases:
    - [pair1_a, pair1_b]
    - [pair2_a, pair2_b]
    - [pair3_a, pair3_b]
    - [pair4_a, pair4_b]
    - [pair5_a, pair5_b]
  contracted: {pair1_a: 0.0528, pair1_b: 0.0410, pair2_a: 0.0338, pair2_b: 0.0554, pair3_a: 0.0360, pair3_b: 0.0099, pair4_a: 0.0363, pair4_b: 0.0387, pair5_a: 0.0288, pair5_b: 0.0347}
  released: {pair1_a: 0.1015, pair1_b: 0.1425, pair2_a: 0.1778, pair2_b: 0.0969, pair3_a: 0.2138, pair3_b: 0.0606, pair4_a: 0.1702, pair4_b: 0.1785, pair5_a: 0.1608, pair5_b: 0.1372}
