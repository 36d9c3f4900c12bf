# The state of a ros2_control joint trajectory controller, published on ~/controller_state
# (ROS 2 Jazzy layout, control_msgs 5.x). header.stamp is the controller's update time.
std_msgs/Header header

string[] joint_names
# set point (what the controller is asked to reach now)
trajectory_msgs/JointTrajectoryPoint reference
# measured value of the controlled joints
trajectory_msgs/JointTrajectoryPoint feedback
# reference minus feedback
trajectory_msgs/JointTrajectoryPoint error
# the controller's output to the hardware
trajectory_msgs/JointTrajectoryPoint output

string[] multi_dof_joint_names
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_reference
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_feedback
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_error
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_output
# the speed scaling the trajectory is executed with (1.0 = nominal)
float64 speed_scaling_factor
