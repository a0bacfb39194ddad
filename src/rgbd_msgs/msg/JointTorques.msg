# Joint torques of inverse dynamics for one camera frame, including the
# hand force measured by the pedal / force sensor.

# Stamp of the camera frame the torques were computed from.
std_msgs/Header header

# Frame number of that camera frame.
uint64 frame_number

# Degree-of-freedom names (same length as the arrays below).
string[] name

# Generalized forces: N m for rotational DoFs, N for translational ones.
float64[] effort

# Residual generalized forces (same units) left unexplained by the model,
# e.g. on DoFs without actuators; zeros when not computed.
float64[] residual
