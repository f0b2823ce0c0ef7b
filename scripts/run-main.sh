#!/usr/bin/env bash
# The main job: set up (scripts/setup.sh, ~1 s when warm), then run the ring gait end to end
# through the ROS 2 nodes (sim_node + actuation_node + gait_node + bag_recorder as separate
# processes over DDS on this machine), print the twist per gait cycle read back from the bag
# and write a plot.
#
#   bash scripts/run-main.sh [--cycles N] [--rate-factor R] [--step-duration S] [--out DIR]
#
# Defaults: 2 cycles, rate factor 5 (0 = as fast as the simulator goes), the ring's gait
# timing, output in out/main_job/ (bag/, twist.png, summary.json, logs/). About 10-20 s.
# Environment: TRUSSBOT_ROS_DOMAIN_ID=<n> forces the domain id (else a free one is claimed).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
# setup.sh, PY, and DDS kept on this machine (test/conftest.py also gives each pytest process
# its own ROS_DOMAIN_ID)
source scripts/env.sh

exec "$PY" -m trussbot_ros.main_job "$@"
