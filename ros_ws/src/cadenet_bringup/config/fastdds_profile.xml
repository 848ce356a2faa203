<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS transports for CADENet on one host: camera frames are megabytes, and over the
     default transports (UDP + a 0.5 MB shared-memory segment) best-effort frames are lost in
     fragments. A large shared-memory segment carries whole frames between local processes;
     UDP stays for discovery and for other hosts. Selected by setup.sh through
     FASTRTPS_DEFAULT_PROFILES_FILE unless the user has set one. maxInitialPeersRange: discovery
     announces itself to the first N participants of each peer host (Fast DDS's default, 4, is fewer
     than one graph has: two participants beyond it met seconds late, and a camera's first frames lost
     their tracks). initialAnnouncements: a participant announces itself 20 times, 250 ms apart, for its
     first 5 s (Fast DDS's default, 5 times 100 ms apart, ends before a node started beside it has
     imported its models: two graphs started side by side, a safety node's detections matched its
     tracker 1.5-4 s late, at the next 3 s lease announcement, and the first frames had no tracks). -->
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
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>20</count>
            <period><sec>0</sec><nanosec>250000000</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
