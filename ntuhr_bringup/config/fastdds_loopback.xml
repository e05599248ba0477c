<?xml version="1.0" encoding="UTF-8" ?>
<!--
  ntuhr's default Fast DDS profile: every participant talks over shared memory and UDPv4 on
  127.0.0.1 only, so nothing the stack starts opens a socket on an external interface.
  Multi-host use: set NTUHR_MULTI_HOST=1 (or point FASTRTPS_DEFAULT_PROFILES_FILE at your own
  profile) before starting any ntuhr command.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>ntuhr_udp_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>ntuhr_shm</transport_id>
      <type>SHM</type>
      <!-- 4 MiB rather than the default 512 KiB: a segment holds each message sent until
           every reader has taken it, and one /depth image (320x240 float32) is 300 KiB, so
           with the default a writer often had no room, and best-effort readers lost the image
           (a third of /depth measured by benchmarks/soak.py) -->
      <segment_size>4194304</segment_size>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="ntuhr_loopback" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>ntuhr_shm</transport_id>
        <transport_id>ntuhr_udp_loopback</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
