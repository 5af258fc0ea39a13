<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile for stereo_node's large messages (a 1280x720 frame publishes
  about 29 MB: a 15 MB colored cloud, 3.7 MB images).

  Fast DDS's built-in shared-memory transport has a 512 KB segment. A message larger than
  the segment goes over UDP instead, in 64 KB fragments that overflow the default socket
  buffers; lost fragments are repaired only at the heartbeat period, so a subscriber in
  another process (rviz, nav2) sees the cloud stall for seconds at a time. The same two
  transports with a 64 MB segment carry the frames through shared memory on one host, and
  over UDP to other hosts as before.

  stereo_node uses it when FASTRTPS_DEFAULT_PROFILES_FILE is unset; set that variable to
  use your own profile instead.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>wave_stereo_shm</transport_id>
      <type>SHM</type>
      <segment_size>67108864</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>wave_stereo_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="wave_stereo_large_data" is_default_profile="true">
    <rtps>
      <useBuiltinTransports>false</useBuiltinTransports>
      <userTransports>
        <transport_id>wave_stereo_shm</transport_id>
        <transport_id>wave_stereo_udp</transport_id>
      </userTransports>
    </rtps>
  </participant>
</profiles>
