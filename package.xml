<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dsmc_ros</name>
  <version>0.1.0</version>
  <description>
    Discrete sliding mode control (DSMC) of a two-link planar arm as ROS 2 nodes: a simulated
    plant, a model-free DSMC / DSMC / computed-torque controller, a bag recorder, and offline
    simulation and analysis tools.
  </description>
  <maintainer email="dsmc_ros@example.org">dsmc_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- rosbags is not packaged for Debian/Ubuntu; rosdep installs it from PyPI through the
       pip key python3-rosbags-pip (added to rosdistro's rosdep/python.yaml in ros/rosdistro
       pull request 37795). Without rosdep: `pip install rosbags`. -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- Imported by the bag repair code (dsmc_ros/bag/repair.py). lz4 and backports.zstd (for
       compressed MCAP chunks) have no rosdep key; they are dependencies of rosbags and come
       with it. Without rosdep: requirements.txt pins all three. -->
  <exec_depend>python3-ruamel.yaml</exec_depend>
  <!-- dsmc_study runs studies on a Dask distributed cluster with dask and distributed. The
       keys are the Debian/Ubuntu package names (Debian 12 has 2022.12; not checked against
       rosdistro's rosdep/python.yaml). Where rosdep does not resolve them, install the
       versions pinned in requirements.txt (2026.8.0) with pip; the cluster's workers need
       the same versions as the machine that runs dsmc_study. -->
  <exec_depend>python3-dask</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <!-- pinocchio, for robot models from a URDF (dsmc_ros/core/pinocchio_model.py, imported
       only when a URDF arm is loaded): ros-jazzy-pinocchio on a ROS 2 machine; on a pip-only
       machine the PyPI wheel pin, pinned in requirements.txt (4.1.0). -->
  <exec_depend>pinocchio</exec_depend>
  <!-- Pillow writes the animation of a run (dsmc_ros/results/animation.py); matplotlib needs it
       too. -->
  <exec_depend>python3-pil</exec_depend>
  <!-- numba, optional: the compiled batch rigid-body kernels of URDF arms
       (dsmc_ros/core/rbd_lanes.py); without it the NumPy kernels run. On a pip-only machine
       the pin of requirements.txt (0.68.1). -->
  <exec_depend>python3-numba</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <!-- The viewer bag's test reads MCAP with Foxglove's mcap and mcap-ros2-support (no rosdep
       keys: pip install the versions of requirements.txt); the report tests use Debian's
       chromium and skip without it (not in CI). -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
