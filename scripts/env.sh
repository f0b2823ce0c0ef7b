# Sourced by scripts/run-*.sh after cd to the repository root: runs setup.sh, sets PY to the
# venv's python and keeps every ROS participant of the run on this machine.
#
# TRUSSBOT_DDS (trussbot_ros/dds_env.py, docs/ros-setup.md "Keeping DDS on this machine"):
#   loopback (default)  Fast DDS profile config/dds_localhost.xml + ROS_AUTOMATIC_DISCOVERY_RANGE=
#                       SYSTEM_DEFAULT: every DDS socket bound to 127.0.0.1, plus shared memory
#   localhost           ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, no profile (sockets on 0.0.0.0)
#   lan                 ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET, no profile (reachable from the LAN)
# OFF, if set, is kept. ROS_STATIC_PEERS is always removed.
bash scripts/setup.sh
PY="${TRUSSBOT_VENV:-$PWD/.venv}/bin/python"
_trussbot_dds="$("$PY" -m trussbot_ros.dds_env)" || { echo "env.sh: DDS environment not set (see above)" >&2; return 2; }
eval "$_trussbot_dds"
unset _trussbot_dds
