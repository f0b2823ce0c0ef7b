# TrussBot hardware calibration — read by `ros2 run trussbot_ros hardware_bridge`
# (parameter `calibration_file`; this file is the default, installed to share/trussbot_ros/config).
#
# UNITS: SI everywhere — metres (m), radians (rad), seconds (s); servo pulse widths in
# microseconds (µs). The spool diameter is in metres: 6.3 mm = 0.0063.
#
# Model, per tendon (see trussbot_ros/servo_calibration.py and docs/hardware.md):
#   spool angle   angle = direction * (length - length_at_zero_m) / (spool_diameter_m / 2)
#                 direction +1: a positive spool angle pays the tendon OUT (longer);
#                 direction -1: a positive spool angle winds it IN (shorter).
#   pulse         linear between the two calibrated points
#                 (angle_min_rad, pulse_min_us) and (angle_max_rad, pulse_max_us);
#                 those two angles are also the travel limits of the spool, so the reachable
#                 tendon lengths are length(angle_min_rad) .. length(angle_max_rad).
#   A setpoint beyond reach is clamped to the nearest reachable length (with a warning) and a
#   pulse outside [pulse_min_us, pulse_max_us] is never sent. pulse_min_us must be >= 544:
#   below that the Arduino/Teensyduino Servo library reads the number as degrees.
#   The same range is sent to the board (SERVO_CONFIG), which clamps to it as well.
#
# Servo: Turnigy TGY-1370A, a standard analog micro servo (paper, Section IV). Assumed travel:
# the RC convention 1000..2000 µs ↔ 90° (±45° = ±0.7854 rad about the 1500 µs centre), i.e.
# ≈ 11.1 µs per degree. Many such servos turn further (≈ 600..2400 µs for ≈ 180°): measure
# yours (docs/hardware.md, "Calibrating a servo") before widening pulse_*_us / angle_*_rad.
# With a 6.3 mm spool, ±0.7854 rad moves a tendon by ±2.47 mm.
#
# THE VALUES BELOW ARE PLACEHOLDERS until every servo has been calibrated on the robot:
# especially length_at_zero_m (tendon length, spool at 0 rad = 1500 µs here) and direction.

version: 1

board:
  description: Teensy 3.2 running StandardFirmata (Teensyduino), USB serial
  # port and baud are ROS parameters of hardware_bridge (default /dev/ttyACM0, 57600)

# Applied to every tendon below unless the tendon sets the key itself.
defaults:
  spool_diameter_m: 0.0063        # m (6.3 mm printed spool)
  direction: -1                   # +1 / -1, see above
  pulse_min_us: 1000              # µs at angle_min_rad
  pulse_max_us: 2000              # µs at angle_max_rad
  angle_min_rad: -0.7854          # rad (-45°), lower travel limit
  angle_max_rad: 0.7854           # rad (+45°), upper travel limit
  # Slew limit of the commanded length; give exactly one of these two:
  max_length_rate_m_s: 0.005      # m/s of tendon length (= 1.59 rad/s of a 6.3 mm spool)
  # max_angle_rate_rad_s: 1.5     # rad/s of spool
  relax_length_rate_m_s: 0.001    # m/s, used by the watchdog's `relax` action (<= max rate)

# Ten tendons: the ring's five actuated pairs (paper Fig. 4 / Section V-C).
# name: must match the tendon names in the TendonCommand setpoints (/tendon_setpoint).
# pin: Teensy pin number = Firmata pin number (pins 0-15 use ANALOG_MESSAGE, 16+ EXTENDED_ANALOG).
# relaxed_length_m (optional): target of the watchdog `relax` action and the start-up pose;
#   default: the longest reachable length (tendon fully paid out).
tendons:
  - {name: pair1_a, pin: 2, length_at_zero_m: 0.100}
  - {name: pair1_b, pin: 3, length_at_zero_m: 0.100}
  - {name: pair2_a, pin: 4, length_at_zero_m: 0.100}
  - {name: pair2_b, pin: 5, length_at_zero_m: 0.100}
  - {name: pair3_a, pin: 6, length_at_zero_m: 0.100}
  - {name: pair3_b, pin: 7, length_at_zero_m: 0.100}
  - {name: pair4_a, pin: 8, length_at_zero_m: 0.100}
  - {name: pair4_b, pin: 9, length_at_zero_m: 0.100}
  - {name: pair5_a, pin: 10, length_at_zero_m: 0.100}
  - {name: pair5_b, pin: 11, length_at_zero_m: 0.100}
