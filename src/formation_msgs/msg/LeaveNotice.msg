# A UAV announces that it leaves the formation (a graceful leave, not a failure), published by
# its monitor on /formation/leave at the step it leaves. Every monitor removes it at the next
# step (Eq. 32 rewires the graph) without a failure report; its agent flies away.

std_msgs/Header header

# The leaving UAV (1-based).
uint8 uav_id
