# What one pod process answers at a wake-up: its agents' commands and which of its monitors' index arrays it
# sent, one message per pod instead of one /uavN/cmd_vel per UAV (scripts/formation fly --layout pods
# --transport pod; docs/design.md, "Speed: the levers"). Published on /pods/<pod>/answers; sim_world reads each
# command as it reads /uavN/cmd_vel, and each monitor as having answered the step of its array, without taking
# the arrays themselves (they are on /pods/<pod>/fdi/index, formation_msgs/PodIndices, sent just before).
# Flat: each field one array over the commands or over the monitors, so that the message costs a few fields to
# build and read whatever the number of UAVs (bags recorded before 2026-12-22 carry the nested form,
# geometry_msgs/TwistStamped[] commands and builtin_interfaces/Time[] monitor_stamps; the tools read both).

# stamp: the newest answer's step time [s] (sim time); frame_id: empty.
std_msgs/Header header

# The pod's name (pod1, pod2, ...).
string pod

# Per command, in one order: the UAV (1-based); the control step it was computed for, as its TwistStamped's
# header.stamp on /uavN/cmd_vel in the per-UAV transport [ns of sim time]; the speed command v_c [m/s] and the
# turn-rate command omega_c [rad/s] (its linear.x and angular.z, in the UAV's body frame uavN/base_link).
uint8[] uav_ids
int64[] command_stamps_ns
float64[] v_c
float64[] omega_c

# The monitors whose index arrays went out in the pod's PodIndices of the same wake-up (1-based), and the
# stamp of each of those arrays (its control step) [ns of sim time], in the same order.
uint8[] monitor_ids
int64[] monitor_stamps_ns
