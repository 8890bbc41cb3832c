# Communication topology as seen by one UAV. UAV ids are 1-based.

std_msgs/Header header

# UAV this row of the topology belongs to.
uint8 uav_id

# UAVs that uav_id receives state from (its in-neighbours).
uint8[] receive_from

# Topology epoch (increments on every reconfiguration).
uint32 epoch

# UAVs isolated as failed so far.
uint8[] failed_ids

# True when the closed-loop formation dynamics are stable.
bool stable

# Max real part of eig(Gamma); negative = stable [1/s].
float64 stability_margin

# True when the communication graph has a directed spanning tree.
bool spanning_tree
