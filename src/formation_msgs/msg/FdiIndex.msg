# One fault-detection index, computed by the monitor of UAV owner_id over a set of members.
# UAV ids are 1-based, as in the paper.

std_msgs/Header header

# UAV whose monitor computed this index.
uint8 owner_id

# UAVs whose states enter the index (1-based ids).
uint8[] member_ids

# Index value [m].
float64 value_m

# value_m divided by the number of members, Eq. 27 [m].
float64 normalised_m

# Detection threshold the normalised index is compared with [m].
float64 threshold_m

# True when normalised_m > threshold_m.
bool over_threshold

# Time the index has been continuously over the threshold [s]; 0 when under it.
float64 seconds_over_s
