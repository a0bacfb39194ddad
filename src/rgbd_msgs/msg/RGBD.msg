# One synchronized RGBD frame of the camera: color plus depth aligned to color.
#
# Frames: both images are in the color camera's optical frame
# (x right, y down, z forward; header.frame_id, e.g. camera_color_optical_frame).
# Because the depth is aligned to color, deproject depth pixels with the
# *color* intrinsics in camera_info, never the depth sensor's own ones.

# Capture time of the frame (camera clock mapped to ROS time) and optical frame.
std_msgs/Header header

# Frame counter of the camera, strictly increasing; a jump means dropped frames.
uint64 frame_number

# Color image, encoding bgr8 or rgb8, width x height of camera_info.
sensor_msgs/Image color

# Depth aligned to color, encoding 16UC1, same width and height as color.
# A pixel value of 0 means "no depth"; metres = value * depth_scale.
sensor_msgs/Image depth

# Metres per depth unit (RealSense D455: 0.001).
float64 depth_scale

# Intrinsics and distortion of the color stream (pixels); the model to
# deproject the aligned depth and to project 3D points back to color pixels.
sensor_msgs/CameraInfo camera_info
