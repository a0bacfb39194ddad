# Parameters of the `biomech` node (defaults). Override with -p NAME:=VALUE or
# another --params-file; `ros2 run <pkg> <exe> --help` lists them.
biomech:
  ros__parameters:
    # mapping_file: session mapping YAML (empty: default model and names)
    # camera_to_lab: camera-to-lab 4x4 transform, 16 values row-major (empty: the mapping's)
    smoothing: kalman  # marker smoothing: kalman, moving_average or none
    solver: daqp  # static-optimization solver: daqp or osqp
    rate_hz: 60.0  # camera frame rate (Hz) for smoothing and IK
    markers_topic: markers  # input rgbd_msgs/MarkerArray topic
    wrench_topic: pedal/wrench  # input geometry_msgs/WrenchStamped topic
    activation_topic: emg/activation  # input rgbd_msgs/MuscleActivation topic
    pose_segments: [thorax, humerus, radius]  # segments whose lab-frame pose is published
    lab_frame: lab  # frame id of the lab frame
