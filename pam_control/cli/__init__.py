"""Console scripts (no ROS)."""
