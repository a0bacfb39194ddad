# Parameters of the `player` node (defaults). Override with -p NAME:=VALUE or
# another --params-file; `ros2 run <pkg> <exe> --help` lists them.
player:
  ros__parameters:
    # bag: rosbag2 folder to replay (mcap or sqlite3)
    rate: 1.0  # playback speed factor (2.0 = twice as fast)
    loop: false  # start again at the end
    start_offset_s: 0.0  # skip this much of the bag (s)
    # topics: topics to replay (empty: all)
    # exclude_topics: topics never replayed
    publish_clock: false  # publish /clock with the bag time
    # wait_for_topics: topics that need a subscriber before playback starts
    min_subscribers: 1  # subscribers each of those topics needs
    wait_timeout_s: 15.0  # longest wait for those subscribers (s)
    restamp: false  # shift top-level header stamps so the bag's start is the playback start
