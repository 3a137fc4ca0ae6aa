"""Tests of the programs as a user runs them: node processes, dsmc_bringup, colcon build."""
