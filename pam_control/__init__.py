"""pam_control: adaptive backstepping control of a pneumatic-muscle joint with input saturation.

Importing this package never imports rclpy: the math lives in :mod:`pam_control.core`, the ROS 2
nodes in :mod:`pam_control.nodes`.
"""

__version__ = '0.1.0'
