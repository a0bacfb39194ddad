# Parameters of the `emg` node (defaults). Override with -p NAME:=VALUE or
# another --params-file; `ros2 run <pkg> <exe> --help` lists them.
emg:
  ros__parameters:
    # mapping_file: session mapping YAML (EMG channels, MVC); empty: default
    raw_topic: emg/raw  # input rgbd_msgs/EmgSamples topic
    mvc_window_s: 1.0  # MVC: length of the highest-envelope window (s)
