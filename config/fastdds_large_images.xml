<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for maskmvs_node and the camera / SLAM processes that feed it (640x480 and larger
  raw images on one machine). Use it in EVERY process of the system (the sender's segment is the one
  that matters):
    export FASTRTPS_DEFAULT_PROFILES_FILE=$PWD/config/fastdds_large_images.xml
  Why: Fast DDS's default shared-memory segment is 512 KB per participant. A 640x480 rgb8 image is
  921 KB, so it does not fit: it is cut into fragments that overrun the segment and the receive
  queue, whole samples are lost (best effort), and with reliable QoS a lost sample (a small pose
  right next to an image, too) waits for the writer's next heartbeat (up to 3 s) while the samples
  after it are held back in order. A 32 MB segment holds about 11 1280x720 images in flight.
  Measured in README.md ("Large images over DDS").
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>maskmvs_shm</transport_id>
      <type>SHM</type>
      <segment_size>33554432</segment_size>
      <port_queue_capacity>512</port_queue_capacity>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>maskmvs_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="maskmvs_large_images" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>maskmvs_shm</transport_id>
        <transport_id>maskmvs_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
