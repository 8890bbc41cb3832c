# Acknowledgement that a participant finished one lockstep simulation step.

# stamp = sim time of the step.
std_msgs/Header header

# Name of the participant (e.g. "uav_3", "monitor_3").
string participant

# Step number acknowledged.
uint64 step
