"""ROS 2 nodes of TrussBot (thin rclpy glue) and the servo board protocol."""
