# A UAV isolated as failed by the FDI monitors. UAV ids are 1-based.

std_msgs/Header header

# UAV declared failed.
uint8 failed_id

# Time the failure was isolated (sim time).
builtin_interfaces/Time isolation_time

# Monitors (UAV ids) whose indices led to the isolation.
uint8[] reporting_ids

# Topology epoch in force when the failure was isolated.
uint32 epoch

# The UAVs isolated before this one, in order: the history this decision extends (its epoch is
# their number + 1). Monitors that disagree in real time settle on one history by these
# (docs/design.md, "Real time: stale data and one history").
uint8[] failed_before

# The whole graph after this isolation (Eq. 32): every survivor, and edges "edge_to[n] receives
# from edge_from[n]".
uint8[] survivors
uint8[] edge_to
uint8[] edge_from

# Real time: monitors whose shared indices were older than the staleness bound, or missing, when
# this was decided (empty in lockstep, where every monitor decides on the same step's entries).
uint8[] stale_ids
