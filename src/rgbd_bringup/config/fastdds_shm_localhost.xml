<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for the RGBD pipeline: a shared-memory transport with a
  32 MB segment, so 2 MB RGBD frames between processes on one machine go
  through shared memory, plus UDPv4 restricted to the loopback interface.
  This variant never sends to another address: the tests, the demo and the
  benchmarks use it (with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>rgbd_shm</transport_id>
      <type>SHM</type>
      <segment_size>33554432</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>rgbd_udp</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="rgbd_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>rgbd_shm</transport_id>
        <transport_id>rgbd_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
