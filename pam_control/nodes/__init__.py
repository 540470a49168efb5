"""ROS 2 nodes: the only place rclpy and the message packages are imported."""
