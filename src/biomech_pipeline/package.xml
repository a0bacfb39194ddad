<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>biomech_pipeline</name>
  <version>0.1.0</version>
  <description>Upper-limb musculoskeletal pipeline on labelled markers: model, scaling, EKF inverse kinematics, inverse dynamics with the hand force, EMG processing, EMG-informed static optimization, validation against an optoelectronic reference.</description>
  <maintainer email="maintainers@rgbd-upper-limb.invalid">RGBD upper-limb maintainers</maintainer>
  <license>MIT</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rgbd_msgs</exec_depend>
  <exec_depend>rgbd_camera</exec_depend>
  <exec_depend>marker_tracker</exec_depend>  <!-- annotate: the viewer and scene colours -->
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-ezc3d-pip</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-biorbd-pip</exec_depend>
  <exec_depend>python3-biobuddy-pip</exec_depend>
  <exec_depend>python3-daqp-pip</exec_depend>
  <exec_depend>python3-osqp-pip</exec_depend>
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>  <!-- the viewer node -->
  <exec_depend>python3-websockets-pip</exec_depend>  <!-- view_client, view_snapshot -->
  <exec_depend>python3-protobuf-pip</exec_depend>
  <exec_depend>python3-opencv</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-quadprog-pip</test_depend>
  <test_depend>python3-opensim-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
