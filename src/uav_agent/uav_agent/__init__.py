"""UAV agent: vehicle dynamics, formation control and its ROS node."""
