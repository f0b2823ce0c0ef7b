<?xml version="1.0" encoding="UTF-8"?>
<!--
  trussbot: Fast DDS (2.14, rmw_fastrtps_cpp of ROS 2 Jazzy) kept on this machine.

  Loaded by every ROS process the project starts through
      FASTRTPS_DEFAULT_PROFILES_FILE=<this file>   and   ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT
  (scripts/env.sh, test/conftest.py, .ci/run; docs/ros-setup.md "Keeping DDS on this machine").

  SYSTEM_DEFAULT hands the participant configuration to this profile alone. With LOCALHOST,
  rmw_fastrtps appends its own shared-memory and UDPv4 transports to whatever a profile says, and
  that UDPv4 transport has no interface list: its send sockets bind 0.0.0.0 and every network
  interface's address. With this profile and SYSTEM_DEFAULT, every socket of the process is bound
  to 127.0.0.1:
    * transports: shared memory + UDPv4 restricted to 127.0.0.1 (send and receive sockets),
      no built-in transports;
    * discovery: unicast only, on 127.0.0.1 (no multicast locators, so no 0.0.0.0 multicast
      socket and no multicast packets), initial peers 127.0.0.1 on the well-known ports of
      participants 0..31 of the domain (maxInitialPeersRange: up to 32 ROS processes per domain
      on this machine, as rmw_fastrtps uses for LOCALHOST);
    * user data: the transports' defaults, i.e. shared memory and UDP on 127.0.0.1.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>trussbot_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>trussbot_udp_loopback</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="trussbot_localhost" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>trussbot_shm</transport_id>
          <transport_id>trussbot_udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <metatrafficUnicastLocatorList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
