"""The entry points: the bringup script, its demo node and the ROS-free core demo."""
