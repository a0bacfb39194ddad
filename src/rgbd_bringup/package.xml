<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rgbd_bringup</name>
  <version>0.1.0</version>
  <description>The node graph of the RGBD upper-limb system, defined once: its nodes, parameters, start and stop order; the pip-only bring-up, the launch files of a full install (both in an optional namespace, so several stations share a DDS domain) and the Fast DDS profiles.</description>
  <maintainer email="maintainers@rgbd-upper-limb.invalid">RGBD upper-limb maintainers</maintainer>
  <license>MIT</license>

  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>rgbd_msgs</exec_depend>
  <exec_depend>rgbd_camera</exec_depend>  <!-- camera, player, recorder; topic names -->
  <exec_depend>marker_tracker</exec_depend>  <!-- tracker -->
  <exec_depend>biomech_pipeline</exec_depend>  <!-- biomech, emg, viewer -->
  <exec_depend>python3-rosbags-pip</exec_depend>  <!-- the session bag's topics -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
