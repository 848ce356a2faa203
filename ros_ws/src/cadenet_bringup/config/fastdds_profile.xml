<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS transports for CADENet on one host: camera frames are megabytes, and over the
     default transports (UDP + a 0.5 MB shared-memory segment) best-effort frames are lost in
     fragments. A large shared-memory segment carries whole frames between local processes;
     UDP stays for discovery and for other hosts. Selected by setup.sh through
     FASTRTPS_DEFAULT_PROFILES_FILE unless the user has set one. maxInitialPeersRange: discovery
     announces itself to the first N participants of each peer host (Fast DDS's default, 4, is fewer
     than one graph has: two participants beyond it met seconds late, and a camera's first frames lost
     their tracks). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>cadenet_shm</transport_id>
      <type>SHM</type>
      <segment_size>33554432</segment_size>
      <port_queue_capacity>1024</port_queue_capacity>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>cadenet_udp</transport_id>
      <type>UDPv4</type>
      <maxInitialPeersRange>32</maxInitialPeersRange>
      <sendBufferSize>8388608</sendBufferSize>
      <receiveBufferSize>8388608</receiveBufferSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="cadenet_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>cadenet_shm</transport_id>
        <transport_id>cadenet_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
