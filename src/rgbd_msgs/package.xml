<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rgbd_msgs</name>
  <version>0.1.0</version>
  <description>
    Messages and services of the RGBD upper-limb motion-capture system:
    RGBD frames, labelled 2D/3D markers, joint kinematics and torques,
    muscle forces, EMG blocks and activations, stage timings; labelling,
    tracker reset and MVC calibration services.
  </description>
  <maintainer email="maintainers@rgbd-upper-limb.invalid">RGBD upper-limb maintainers</maintainer>
  <license>MIT</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>builtin_interfaces</depend>
  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>sensor_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <test_depend>ament_cmake_pytest</test_depend>
  <test_depend>python3-pytest</test_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
