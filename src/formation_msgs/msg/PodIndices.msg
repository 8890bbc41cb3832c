# The index arrays of one pod's monitors, one message per pod instead of one /uavN/fdi/index per UAV
# (scripts/formation fly --layout pods --transport pod; docs/design.md, "Speed: the levers").
# Published on /pods/<pod>/fdi/index; the other pods hand each array to their monitors that hear its owner
# (sim_world reads the monitors' answers from /pods/<pod>/answers, formation_msgs/PodAnswers).

# stamp: the newest array's step time [s] (sim time); frame_id: empty.
std_msgs/Header header

# The pod's name (pod1, pod2, ...).
string pod

# Each as its monitor publishes it on /uavN/fdi/index in the per-UAV transport (owner_id names the monitor).
FdiIndexArray[] arrays
