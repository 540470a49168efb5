"""The ROS-free math core: models, the paper's controller, references, simulator, metrics.

Importing it never imports rclpy, a message package or rosbags (tested).
"""
