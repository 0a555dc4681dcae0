# State of a joint trajectory controller, as joint_trajectory_controller publishes it
# (Jazzy's layout, control_msgs 5.3 and later).

# Stamp: the controller update this state belongs to.
std_msgs/Header header

string[] joint_names
# Set point.
trajectory_msgs/JointTrajectoryPoint reference
# Measured state.
trajectory_msgs/JointTrajectoryPoint feedback
# reference - feedback.
trajectory_msgs/JointTrajectoryPoint error
# What the controller commands (here: effort).
trajectory_msgs/JointTrajectoryPoint output

string[] multi_dof_joint_names
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_reference
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_feedback
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_error
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_output

# Fraction of real time at which the trajectory is sampled (1.0: unscaled).
float64 speed_scaling_factor
