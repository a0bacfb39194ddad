<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for the RGBD pipeline: a shared-memory transport with a
  32 MB segment, so 2 MB RGBD frames between processes on one machine go
  through shared memory (measured: ~3 ms instead of ~13 ms over UDP), plus
  UDPv4 for everything else (other machines, robots).
  Use: export FASTRTPS_DEFAULT_PROFILES_FILE=$PWD/src/rgbd_bringup/config/fastdds_shm.xml
  (the bring-up, python -m rgbd_bringup.commands.bringup, sets it by itself)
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
