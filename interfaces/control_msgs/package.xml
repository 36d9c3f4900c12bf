<?xml version="1.0"?>
<package format="3">
  <name>control_msgs</name>
  <version>0.1.0</version>
  <description>
    The one message of ROS 2 Jazzy's control_msgs that actsync_ros reads
    (JointTrajectoryControllerState), defined from its public interface so that the live node
    can subscribe to a trajectory controller's ~/controller_state where no ROS 2 installation
    provides the package. Type name and layout are those of
    control_msgs/msg/JointTrajectoryControllerState, so it matches real controllers' topics.
  </description>
  <maintainer email="maintainers@actsync.invalid">actsync_ros maintainers</maintainer>
  <!-- the upstream package (ros-controls/control_msgs) is BSD-3-Clause -->
  <license>BSD-3-Clause</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>std_msgs</depend>
  <depend>trajectory_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
