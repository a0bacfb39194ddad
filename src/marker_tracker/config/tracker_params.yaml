# Parameters of the `tracker` node (defaults). Override with -p NAME:=VALUE or
# another --params-file; `ros2 run <pkg> <exe> --help` lists them.
tracker:
  ros__parameters:
    # config_file: tracker YAML (or the original tool's project JSON)
    # labels_file: labels YAML applied automatically (empty: use the service)
    auto_label: false  # without labels_file: label automatically when possible
    auto_label_every: 10  # auto_label: try every n-th frame until labelled
    input_mode: rgbd  # rgbd (one RGBD topic) or separate (color/depth/info)
    rgbd_topic: camera/rgbd  # input rgbd_msgs/RGBD topic
    color_topic: camera/camera/color/image_raw  # separate: color image
    depth_topic: camera/camera/aligned_depth_to_color/image_raw  # separate: depth aligned to color
    camera_info_topic: camera/camera/color/camera_info  # separate: color info
    depth_scale_m: 0.001  # separate: metres per depth unit (16UC1 in mm)
    input_qos: SENSOR_DATA  # QoS profile of the input: SENSOR_DATA or DEFAULT
    publish_annotated: true  # publish /tracker/annotated_image
    annotated_every: 6  # publish the annotated image every n-th frame
    opencv_threads: 1  # OpenCV worker threads for the node's image work: 1 runs it on the node's own thread (on a few cores the pool's spin-waits cost more CPU than they save time); 0: OpenCV's default, one per core
