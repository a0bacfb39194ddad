"""Camera side of the RGBD upper-limb system.

Holds the message helpers every package shares: `frames` (numpy containers),
`conversions` (containers <-> rclpy / rosbags messages), `typestore` (rosbags
types of rgbd_msgs), and the `bag_info` tool.
"""
