# Parameters of the `camera` node (defaults). Override with -p NAME:=VALUE or
# another --params-file; `ros2 run <pkg> <exe> --help` lists them.
camera:
  ros__parameters:
    source: realsense  # realsense, realsense_file, folder or synthetic
    # path: the .bag (realsense_file) or PNG folder (folder)
    # serial_no: RealSense serial number (empty: the first device)
    loop: false  # files: start again at the end
    rate_hz: 0.0  # folder/synthetic/files: frames per second (0: the recorded)
    restamp: true  # stamp frames with the time they are read (files, folder)
    frame_id: camera_color_optical_frame  # optical frame of the color stream
    retry_period_s: 2.0  # realsense: wait between connection attempts (s)
    wait_for_subscriber_s: 0.0  # wait up to this long for wait_for_count subscribers of wait_for_topic (s)
    wait_for_topic: camera/rgbd  # the output topic wait_for_subscriber_s watches
    wait_for_count: 1  # subscribers of wait_for_topic to wait for
    rgb_camera.color_profile: 848,480,60  # color stream W,H,FPS
    depth_module.depth_profile: 848,480,60  # depth stream W,H,FPS
    align_depth.enable: true  # align depth to color
    color_qos: SENSOR_DATA  # QoS of the color topics and camera/rgbd
    depth_qos: SENSOR_DATA  # QoS of the depth topics
    publish_compat_topics: true  # also publish realsense2_camera's topics
