<?xml version="1.0" encoding="UTF-8" ?>
<!--
  UDP-only variant of fastdds_loopback.xml, used by ntuhr's own supervisor processes
  (bringup's graph monitor): a participant without shared memory never maps other
  processes' segments, so it can remove the ones a crashed node left behind.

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
    </transport_descriptors>
  <participant profile_name="ntuhr_loopback_udp" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>ntuhr_udp_loopback</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
