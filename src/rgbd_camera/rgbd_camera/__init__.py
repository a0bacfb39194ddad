"""Camera side of the RGBD upper-limb system.

Shared by every package: `frames` (numpy containers), `conversions`
(containers <-> rclpy / rosbags messages), `typestore` (rosbags types of
rgbd_msgs). Camera sources: `synthetic` (a rendered RGBD camera) and
`folder_recording` (the original tool's PNG folders). Tools: `bag_info`.
"""
