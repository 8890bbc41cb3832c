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
