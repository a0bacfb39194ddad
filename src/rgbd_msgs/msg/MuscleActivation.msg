# Processed EMG: the envelope of each channel normalized by its maximal
# voluntary contraction (MVC), used as measured muscle activation.

# Time of the newest raw sample the envelope includes.
std_msgs/Header header

# Muscle / channel names (same length as activation).
string[] name

# Normalized EMG envelope, dimensionless, clipped to [0, 1].
float64[] activation
