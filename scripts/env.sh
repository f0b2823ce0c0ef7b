# Sourced by scripts/run-*.sh after cd to the repository root: runs setup.sh, sets PY to the
# venv's python and keeps every ROS participant of the run on this machine (discovery range
# LOCALHOST unless OFF was asked for; no static peers).
bash scripts/setup.sh
PY="${TRUSSBOT_VENV:-$PWD/.venv}/bin/python"
if [[ "${ROS_AUTOMATIC_DISCOVERY_RANGE:-}" != "OFF" ]]; then
  export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
fi
unset ROS_STATIC_PEERS
