"""The graph's default topic and service names (ARCHITECTURE.md §3) and their types.

Topic names are relative: a node resolves them in its namespace, so a graph started
with `bringup --namespace station1` (or `__ns:=/station1` on a full install) publishes
/station1/markers, ... and several stations share one DDS network; in the root
namespace they are /markers, ... . Services are private to their node (`~/reset` of the
node `tracker` is /tracker/reset in the root namespace). Bags keep full names: a bag of
the root graph holds /markers (`in_root`); the player publishes a bag's topics in its own
namespace (`relative`). ROS-free.
"""

from __future__ import annotations

RGBD = "camera/rgbd"
# a node's copy of a topic at a live view's rate, sent only while subscribed
# (ros_node.ThrottledCopy): camera/rgbd -> camera/rgbd_throttle
THROTTLE_SUFFIX = "_throttle"
RGBD_THROTTLE = RGBD + THROTTLE_SUFFIX
COLOR_IMAGE = "camera/camera/color/image_raw"  # realsense2_camera-compatible names
COLOR_INFO = "camera/camera/color/camera_info"
DEPTH_IMAGE = "camera/camera/aligned_depth_to_color/image_raw"
DEPTH_INFO = "camera/camera/aligned_depth_to_color/camera_info"
MARKERS = "markers"
TRACKER_TIMING = "tracker/timing"
ANNOTATED_IMAGE = "tracker/annotated_image"
WRENCH = "pedal/wrench"
EMG_RAW = "emg/raw"
EMG_ACTIVATION = "emg/activation"
JOINT_STATES = "biomech/joint_states"
KINEMATICS = "biomech/kinematics"
JOINT_TORQUES = "biomech/joint_torques"
MUSCLE_FORCES = "biomech/muscle_forces"
BIOMECH_TIMING = "biomech/timing"
SCENE = "biomech/scene"
POSE_PREFIX = "biomech/pose"  # one geometry_msgs/PoseStamped per segment: biomech/pose/<segment>
TF = "tf"  # /tf in the root namespace, where RViz and tf2 listen
ROBOT_DESCRIPTION = "robot_description"
# a synthetic session's exact truth, beside its inputs (biomech_pipeline simulate)
GROUND_TRUTH_MARKERS = "ground_truth/markers"
GROUND_TRUTH_JOINT_STATES = "ground_truth/joint_states"
GROUND_TRUTH_KINEMATICS = "ground_truth/kinematics"
GROUND_TRUTH_JOINT_TORQUES = "ground_truth/joint_torques"

# services, private to the node that offers them
LABEL_MARKERS = "~/label_markers"  # tracker
RESET_TRACKER = "~/reset"  # tracker
MVC_CALIBRATION = "~/mvc_calibration"  # emg

TYPES = {  # message type by topic (the scene, visualization_msgs, is the biomech node's own)
    RGBD: "rgbd_msgs/msg/RGBD",
    COLOR_IMAGE: "sensor_msgs/msg/Image",
    COLOR_INFO: "sensor_msgs/msg/CameraInfo",
    DEPTH_IMAGE: "sensor_msgs/msg/Image",
    DEPTH_INFO: "sensor_msgs/msg/CameraInfo",
    MARKERS: "rgbd_msgs/msg/MarkerArray",
    TRACKER_TIMING: "rgbd_msgs/msg/StageTimings",
    ANNOTATED_IMAGE: "sensor_msgs/msg/Image",
    WRENCH: "geometry_msgs/msg/WrenchStamped",
    EMG_RAW: "rgbd_msgs/msg/EmgSamples",
    EMG_ACTIVATION: "rgbd_msgs/msg/MuscleActivation",
    JOINT_STATES: "sensor_msgs/msg/JointState",
    KINEMATICS: "rgbd_msgs/msg/JointKinematics",
    JOINT_TORQUES: "rgbd_msgs/msg/JointTorques",
    MUSCLE_FORCES: "rgbd_msgs/msg/MuscleForces",
    BIOMECH_TIMING: "rgbd_msgs/msg/StageTimings",
    GROUND_TRUTH_MARKERS: "rgbd_msgs/msg/MarkerArray",
    GROUND_TRUTH_JOINT_STATES: "sensor_msgs/msg/JointState",
    GROUND_TRUTH_KINEMATICS: "rgbd_msgs/msg/JointKinematics",
    GROUND_TRUTH_JOINT_TORQUES: "rgbd_msgs/msg/JointTorques",
}

# the biomech node's per-frame results (live and in `analyze`'s bag)
BIOMECH_OUTPUTS = (JOINT_STATES, KINEMATICS, JOINT_TORQUES, MUSCLE_FORCES)
# what a session's graph computes and the bring-up records
SESSION_OUTPUTS = (MARKERS, TRACKER_TIMING, EMG_ACTIVATION, *BIOMECH_OUTPUTS, BIOMECH_TIMING)
# what a recorded session feeds the graph
SESSION_INPUTS = (RGBD, WRENCH, EMG_RAW)


def in_root(name: str) -> str:
    """The full name of a relative `name` in the root namespace (as a root graph's bag
    holds it): `markers` -> `/markers`."""
    return "/" + relative(name)


def relative(name: str) -> str:
    """`name` (full or relative) as a relative name: `/camera/rgbd` -> `camera/rgbd`."""
    return name.lstrip("/")
