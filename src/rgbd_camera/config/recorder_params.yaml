# Parameters of the `recorder` node (defaults). Override with -p NAME:=VALUE or
# another --params-file; `ros2 run <pkg> <exe> --help` lists them.
recorder:
  ros__parameters:
    # output: rosbag2 folder to create
    # topics: topics to record
    storage: mcap  # bag storage: mcap or sqlite3
    discovery_period_s: 0.5  # how often to look for new publishers (s)
    depth: 100  # subscription queue depth (messages)
