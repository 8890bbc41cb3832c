# The agent commands of one pod process, one message per pod instead of one /uavN/cmd_vel per UAV
# (scripts/formation fly --layout pods --transport pod; docs/design.md, "One message per pod and step").
# Published on /pods/<pod>/cmd_vel; sim_world reads each entry as it reads /uavN/cmd_vel.

# stamp: the newest command's step time [s] (sim time); frame_id: empty.
std_msgs/Header header

# The pod's name (pod1, pod2, ...).
string pod

# The UAV of each command (1-based), in the order of commands.
uint8[] uav_ids

# Each as its agent publishes it on /uavN/cmd_vel in the per-UAV transport: header.stamp the control step
# it was computed for, frame_id uavN/base_link, linear.x the speed command v_c [m/s], angular.z the turn-rate
# command omega_c [rad/s].
geometry_msgs/TwistStamped[] commands
