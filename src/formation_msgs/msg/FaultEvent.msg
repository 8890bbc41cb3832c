# Ground truth of an injected fault, for scoring only.
# Never read by agents or monitors.

string KIND_STOP=stop

std_msgs/Header header

# UAV the fault was injected into (1-based).
uint8 uav_id

# Fault kind, one of the KIND_* constants.
string kind

# Time the fault took effect (sim time).
builtin_interfaces/Time onset
