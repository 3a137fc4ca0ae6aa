"""Tests without ROS: math, params, results, bags (rosbags), status lines, the supervisor."""
