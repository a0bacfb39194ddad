# Processing time of each stage of a node for one camera frame, for latency
# tables and diagnostics.

# Stamp of the camera frame that was processed.
std_msgs/Header header

# Frame number of that camera frame.
uint64 frame_number

# Stage names, e.g. "tracking_2d", "correction_3d", "ik", "id", "so".
string[] stage

# Wall-clock duration of each stage (milliseconds).
float64[] duration_ms
