# What one pod process answers at a wake-up: its agents' commands and which of its monitors' index arrays it
# sent, one message per pod instead of one /uavN/cmd_vel per UAV (scripts/formation fly --layout pods
# --transport pod; docs/design.md, "Speed: the levers"). Published on /pods/<pod>/answers; sim_world reads each
# command as it reads /uavN/cmd_vel, and each monitor as having answered the step of its array, without taking
# the arrays themselves (they are on /pods/<pod>/fdi/index, formation_msgs/PodIndices, sent just before).

# stamp: the newest answer's step time [s] (sim time); frame_id: empty.
std_msgs/Header header

# The pod's name (pod1, pod2, ...).
string pod

# The UAV of each command (1-based), in the order of commands.
uint8[] uav_ids

# Each as its agent publishes it on /uavN/cmd_vel in the per-UAV transport: header.stamp the control step
# it was computed for, frame_id uavN/base_link, linear.x the speed command v_c [m/s], angular.z the turn-rate
# command omega_c [rad/s].
geometry_msgs/TwistStamped[] commands

# The monitors whose index arrays went out in the pod's PodIndices of the same wake-up (1-based), and the
# stamp of each of those arrays (its control step), in the same order.
uint8[] monitor_ids
builtin_interfaces/Time[] monitor_stamps
