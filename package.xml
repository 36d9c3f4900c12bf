<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>actsync_ros</name>
  <version>0.1.0</version>
  <description>Audit and repair temporal action-label misalignment in robot demonstration logs:
    a live monitor node, offline bag/MCAP/HDF5 audits and RoboMimic repair.</description>
  <maintainer email="maintainers@actsync.invalid">actsync_ros maintainers</maintainer>
  <license>MIT</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-sklearn</exec_depend>
  <exec_depend>python3-h5py</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- No rosdep key exists for the other offline readers' dependencies: mcap, pyarrow,
       lz4, zstandard, apsw, backports.zstd and threadpoolctl come from pip, pinned in
       requirements-core.txt (`pip install -r requirements-core.txt`, or `pip install .`,
       which installs them all). python3-rosbags-pip is rosdep's pip key for rosbags. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
