"""Rigs the tests share: paths, in-process ROS, processes, dummy children, known messages.

Each module names what it needs: `paths`, `cdr`, `dummy_children` and `processes` need no ROS
(the unit tests use them); `ros` needs rclpy (the node and system tests).
"""
