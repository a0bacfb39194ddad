# Result of the EMG-informed static optimization for one camera frame.

# Solver outcome (status field).
uint8 STATUS_SOLVED = 0           # optimum found within tolerance
uint8 STATUS_INACCURATE = 1       # stopped at the iteration limit; result usable with care
uint8 STATUS_FAILED = 2           # no usable result: activations and forces are NaN
uint8 STATUS_SKIPPED = 3          # not computed (e.g. missing kinematics): arrays are NaN

# Stamp of the camera frame the forces were computed from.
std_msgs/Header header

# Frame number of that camera frame.
uint64 frame_number

# Muscle names of the model (same length as activation and force).
string[] name

# Muscle activations, dimensionless in [0, 1].
float64[] activation

# Muscle (tendon) forces, newtons, >= 0.
float64[] force

# Names of the degrees of freedom of residual_torque.
string[] joint_name

# Residual generalized forces added to balance the joint torques (N m or N).
float64[] residual_torque

# One of the STATUS_* constants above.
uint8 status

# Value of the optimization's cost function at the solution (dimensionless).
float64 cost

# Solver iterations used.
uint32 iterations
