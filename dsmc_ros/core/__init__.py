"""The math of dsmc_ros: arm model, plant step, control laws, reference, simulation.

Plain Python and NumPy, no rclpy: the offline tools and the ROS nodes call these same functions.
"""
