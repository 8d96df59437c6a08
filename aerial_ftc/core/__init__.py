"""ROS-free numerical core: plant, mixer, profiles, controllers, scenarios and metrics.

Nothing under this package imports rclpy or a message package (a test enforces it).
"""

from . import native as _native

_native.install()     # the hot modules' Cython builds, where built for their present source
