"""What the node executables share, with rclpy: the spin loop and the guarded lifecycle
services (lifecycle), parameters declared from the core records (parameters), message
conversion, QoS and /diagnostics (messages), and intra-process delivery in a composed
process (intra)."""
