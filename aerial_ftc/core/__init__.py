"""ROS-free numerical core: plant, mixer, profiles, controllers, scenarios and metrics.

Nothing under this package imports rclpy or a message package (a test enforces it).
"""
