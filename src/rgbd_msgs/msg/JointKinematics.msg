# Joint kinematics of the musculoskeletal model for one camera frame.
#
# Angles follow the model's generalized coordinates: rotational DoFs in
# radians, translational DoFs in metres; derivatives per second.

# Stamp of the camera frame the kinematics were computed from.
std_msgs/Header header

# Frame number of that camera frame.
uint64 frame_number

# Degree-of-freedom names, e.g. "humerus_RotY" (same length as the arrays below).
string[] name

# Generalized coordinates q (rad or m).
float64[] position

# Generalized velocities qdot (rad/s or m/s).
float64[] velocity

# Generalized accelerations qddot (rad/s^2 or m/s^2).
float64[] acceleration
