# All labelled markers computed from one camera frame.

# Stamp and frame_id copied from the RGBD frame the markers come from
# (the camera's optical frame), so latency is measurable end to end.
std_msgs/Header header

# Frame number of that RGBD frame.
uint64 frame_number

# One entry per marker of the marker set, in the tracker's configured order.
Marker[] markers
