"""rclpy nodes over the core: plant simulator, fault observer, controller, fault injector.

Each node is thin: it converts messages to and from the core's numbers (``convert``), holds
parameters, and calls one core object per message. Topic names are relative (a namespace
runs several vehicles); frames and units follow REP 103 (docs/ros.md, Topics).
"""
