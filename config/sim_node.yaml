# Example parameters for sim_node (units in the comments; docs/ros-nodes.md has them all):
#   ros2 run trussbot_ros sim_node --ros-args --params-file config/sim_node.yaml
#   .venv/bin/sim_node --ros-args --params-file config/sim_node.yaml      (PyPI-wheel set-up)
# The installed copy is share/trussbot_ros/config/sim_node.yaml.
sim_node:
  ros__parameters:
    config: ring                  # gripper | two-chain | ring | path to a configuration YAML
    rate_factor: 1.0              # simulated s per wall s (1 = real time; 0 = as fast as possible)
    command_source: tendon_cmd    # tendon_cmd: validate + ramp /tendon_cmd in-process
                                  # tendon_setpoint: follow actuation_node's /tendon_setpoint
    setpoint_timeout: 0.0         # s (sim): tendon_setpoint only, hold while the newest is older (0: never)
    publish_every: 1              # steps between /truss/vertices + /tendon_state messages
    marker_rate_hz: 10.0          # Hz (wall), maximum rate of /truss/markers
    tendon_speed: 0.1                # m/s, in-process ramp of tendon maximum lengths
    out_of_range: reject          # reject | clamp commands outside a tendon's [min, max]
    publish_clock: true           # /clock in simulation time (use_sim_time for the others)
    frame_id: world
    tension_scale: 2.0            # N, tendon drawn full red
    start_paused: false
    stats_period: 5.0             # s (wall) between real-time-factor log lines
