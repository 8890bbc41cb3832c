# The index arrays of one pod's monitors, one message per pod instead of one /uavN/fdi/index per UAV
# (scripts/formation fly --layout pods --transport pod; docs/design.md, "Speed: the levers").
# Published on /pods/<pod>/fdi/index; the other pods hand each array to their monitors that hear its owner
# (sim_world reads the monitors' answers from /pods/<pod>/answers, formation_msgs/PodAnswers).
#
# Flat: each field is one array over the pod's arrays, or over all their entries, so that a message of 50
# arrays is a few dozen fields whatever the number of entries (a nested FdiIndexArray[] of 50 arrays took
# 3 ms to deserialize in Python, these 50 us: docs/design.md, "The index arrays as messages, measured").
# Array a holds the same values as the FdiIndexArray its monitor would publish on /uavN/fdi/index in the
# per-UAV transport (formation_ros.conversions.pod_indices_msg and pod_indices_of). Older bags carry the
# nested form of this message (FdiIndexArray[] arrays); the flight record reads either.

# stamp: the newest array's step time [s] (sim time); frame_id: empty.
std_msgs/Header header

# The pod's name (pod1, pod2, ...).
string pod

# -- one value per array, in the order the pod's monitors published them --
# The monitor (1-based UAV id), as FdiIndexArray.owner_id.
uint8[] owner_ids
# The array's control step time [ns] (sim time), as FdiIndexArray.header.stamp.
int64[] stamps_ns
# FdiIndexArray.epoch, .method, .leaving.
uint32[] epochs
string[] methods
bool[] leaving
# How many of the entries below, of receive_from and of removed_ids each array has, in array order.
uint16[] index_counts
uint16[] receive_from_counts
uint16[] removed_counts

# -- the arrays' FdiIndexArray.receive_from, removed_ids and removed_left, one after another --
uint8[] receive_from
uint8[] removed_ids
bool[] removed_left

# -- one value per entry (an FdiIndex), the arrays' entries one after another --
uint8[] entry_owner_ids
# How many members each entry has; the members, one entry's after another.
uint8[] member_counts
uint8[] member_ids
float64[] value_m
float64[] normalised_m
float64[] threshold_m
bool[] over_threshold
float64[] seconds_over_s
