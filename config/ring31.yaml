# The paper's 31-module ring (Section V-C, Fig. 4, 8-9): five tendon pairs actuated in sequence,
# each pair releasing as the next contracts. Layout found by tools/ring_layout_search.py
# (stage 1: greedy per phase in the full simulator; stage 3: contracted = 0.65 x phase-start
# distance, iterated to a fixed point); see docs/ring-gait.md.
# Each tendon's spool end (a) is on its own module: ten distinct motor modules.
# 5 cycles (gravity, ground, friction on; self-collision off, see below): tracked edge (module 0,
# v0-v1) -47.2, -27.0, -2.9, +0.8, -0.2 deg per cycle; mean over all modules -19.2, -10.8, -17.6,
# -14.2, -11.6 deg per cycle; centroid drift 6.3 mm. The paper reports 360 deg per cycle: not
# reached in this model (docs/ring-gait.md says why).
#
# params.self_collision is OFF, on purpose: with it on, solid-tetrahedron self-collision (GJK on
# the modules' convex hulls) jams this ring's eversion — even a uniform torque of 0.2 N m per
# module about the mean circle turns the modules only ~6 deg before touching modules (3 pairs)
# stop it, while without collision the same torque everts the ring continuously. The hardware
# modules are open frames of six bars, through which corners of neighbours can pass; solid
# tetrahedra are a conservative stand-in. With collision on, this gait gives the numbers in
# docs/ring-gait.md ("with self-collision").
# Tendon 'a' end = spool (motor module), 'b' end = the far joint; lengths in m.
name: ring31
description: 31-module prestressed ring with five tendon pairs (layout from tools/ring_layout_search.py)
experiment: ring
truss:
  builder: ring
  modules: 31
  side: 0.0575
mass:
  module: 0.025
params: {self_collision: false}
tendons:
  - {name: pair1_a, a: [6, 0], b: [30, 3], min_length: 0.005, max_length: 0.3}
  - {name: pair1_b, a: [19, 0], b: [25, 2], min_length: 0.005, max_length: 0.3}
  - {name: pair2_a, a: [2, 0], b: [28, 2], min_length: 0.005, max_length: 0.3}
  - {name: pair2_b, a: [4, 3], b: [14, 2], min_length: 0.005, max_length: 0.3}
  - {name: pair3_a, a: [14, 1], b: [19, 3], min_length: 0.005, max_length: 0.3}
  - {name: pair3_b, a: [17, 2], b: [23, 2], min_length: 0.005, max_length: 0.3}
  - {name: pair4_a, a: [0, 3], b: [23, 2], min_length: 0.005, max_length: 0.3}
  - {name: pair4_b, a: [15, 2], b: [18, 2], min_length: 0.005, max_length: 0.3}
  - {name: pair5_a, a: [13, 3], b: [19, 2], min_length: 0.005, max_length: 0.3}
  - {name: pair5_b, a: [16, 3], b: [22, 2], min_length: 0.005, max_length: 0.3}
gait:
  steps_per_phase: 48
  phases:
    - [pair1_a, pair1_b]
    - [pair2_a, pair2_b]
    - [pair3_a, pair3_b]
    - [pair4_a, pair4_b]
    - [pair5_a, pair5_b]
  contracted: {pair1_a: 0.0629, pair1_b: 0.0366, pair2_a: 0.0336, pair2_b: 0.0159, pair3_a: 0.0568, pair3_b: 0.0238, pair4_a: 0.0486, pair4_b: 0.0352, pair5_a: 0.0331, pair5_b: 0.0435}
  released: {pair1_a: 0.1340, pair1_b: 0.1881, pair2_a: 0.1095, pair2_b: 0.1551, pair3_a: 0.1664, pair3_b: 0.1082, pair4_a: 0.1548, pair4_b: 0.0946, pair5_a: 0.1241, pair5_b: 0.1644}
