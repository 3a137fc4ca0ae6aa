"""dsmc_ros: discrete sliding mode control of a two-link arm, as ROS 2 Jazzy nodes."""

__version__ = '0.1.0'
