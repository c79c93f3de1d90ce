<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the HEV workspace for ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
  (scripts/env.sh points FASTRTPS_DEFAULT_PROFILES_FILE here unless you set it yourself).

  The discovery range alone stops Fast DDS from looking for peers beyond this machine, but
  its UDP receive sockets (discovery and data, ports 7400 + 250 * domain + ...) are still
  bound to 0.0.0.0, so any host that can reach this one can send to them. This profile binds
  them to 127.0.0.1 and keeps shared memory for the data between processes, as Fast DDS does
  by default. It does not apply when you widen the range (see README, "Network").
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>hev_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>hev_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="hev_localhost" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>hev_shm</transport_id>
          <transport_id>hev_udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
