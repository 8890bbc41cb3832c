# Ground truth of an injected fault, for scoring only.
# Never read by agents or monitors.

# The kinds of formation_core.dynamics.FAILURES (one table: README "Failure kinds").
string KIND_STOP=stop
string KIND_FREEZE=freeze
string KIND_DRIFT=drift
string KIND_DEGRADED=degraded
string KIND_CRASH=crash
string KIND_HANG=hang

std_msgs/Header header

# UAV the fault was injected into (1-based).
uint8 uav_id

# Fault kind, one of the KIND_* constants.
string kind

# Time the fault took effect (sim time).
builtin_interfaces/Time onset

# The kind's VALUE as applied (drift: rate [rad/s^2]; degraded: factor); NaN for a kind that takes none.
float64 value
