# All indices of one monitor for one control step, published as one message so that
# sharing is atomic.

std_msgs/Header header

# UAV whose monitor computed the indices (1-based).
uint8 owner_id

# Topology epoch the indices were computed on (increments on every reconfiguration).
uint32 epoch

# Index method: "paper" (the paper's index) or "residual".
string method

FdiIndex[] indices

# True on the step this monitor's UAV announces that it leaves the formation (a graceful leave):
# every monitor removes it at the next step, without a failure report (docs/design.md).
bool leaving

# Local information (fdi.local: each monitor hears only its neighbourhood, docs/design.md): the owner UAV's
# receive-from row after this step (the one its agent uses from the next step), and the UAVs its monitor
# has removed, in order, each with whether it left the formation (else it was isolated).  Empty when the
# monitor decides on every monitor's entries.
uint8[] receive_from
uint8[] removed_ids
bool[] removed_left
