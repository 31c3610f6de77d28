<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS transports for camera-sized messages (docs/node.md, "Large images over DDS").

  Stock Fast DDS gives each process a 512 kB shared-memory segment, smaller than one
  camera image, so images fall back to fragmented UDP and best-effort readers lose most
  of them. This profile replaces the built-in transports with a 32 MB shared-memory
  segment (same host) plus UDPv4 with 4 MB socket buffers (other hosts).

  EVERY process on the path needs it - the camera driver, flow_node and each consumer:
      export FASTRTPS_DEFAULT_PROFILES_FILE=<install>/share/semarflow_ros/config/fastdds_large_images.xml
  `semarflow node`, `semarflow play` and flow_node.launch.py set it when it is unset.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>semarflow_shm</transport_id>
        <type>SHM</type>
        <segment_size>33554432</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>semarflow_udp</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="semarflow_large_images" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>semarflow_shm</transport_id>
          <transport_id>semarflow_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
