"""
cadenet_fastdds_profile: write the Fast DDS profile of one host of a CADENet graph split across machines.

    cadenet_fastdds_profile --peers 10.0.0.1,10.0.0.2 > car.xml              # the car computer
    cadenet_fastdds_profile --peers 10.0.0.1,10.0.0.2 --no-shm > gpu.xml     # the GPU machine
    export FASTRTPS_DEFAULT_PROFILES_FILE=$PWD/car.xml                       # before cadenet_launch

Discovery is explicit (initial peers: every host's address, this one's included), so no multicast
is needed on the network. Shared memory (a 32 MB segment, as config/fastdds_profile.xml) carries
megabyte camera frames between the processes of one host; UDP (8 MB socket buffers) between hosts.
``--no-shm`` makes a host's processes talk UDP only, e.g. for a host that only shares a machine with
the others in a test. Use the same ROS_DOMAIN_ID on every host, and leave ROS_AUTOMATIC_DISCOVERY_RANGE
unset (LOCALHOST would confine discovery to this machine).
"""
from __future__ import annotations

import argparse
import ipaddress
import sys
from xml.sax.saxutils import escape

SEGMENT_BYTES = 32 << 20
# participants per host that discovery announces itself to (Fast DDS's default, 4, is fewer than one graph has),
# as in config/fastdds_profile.xml
INITIAL_PEERS_RANGE = 32
# a participant's first announcements, as in config/fastdds_profile.xml: 20, 250 ms apart, span a node's start-up
# (Fast DDS's default, 5 in 0.5 s, was over before a node started beside it had imported its models, and the two met
# only at the next lease announcement, seconds later)
INITIAL_ANNOUNCEMENTS = 20
INITIAL_ANNOUNCEMENT_PERIOD_NS = 250_000_000


def make_profile(peers, shared_memory: bool = True, segment_bytes: int = SEGMENT_BYTES) -> str:
    """Return the profile XML; ``peers`` are IPv4 addresses (ValueError on anything else)."""
    addresses = [str(ipaddress.IPv4Address(p.strip())) for p in peers if p.strip()]
    if not addresses:
        raise ValueError("at least one peer address is needed")
    transports = ("<transport_id>cadenet_shm</transport_id>" if shared_memory else "") + \
        "<transport_id>cadenet_udp</transport_id>"
    locators = "\n".join(f"          <locator><udpv4><address>{escape(a)}</address></udpv4></locator>"
                         for a in addresses)
    return f"""<?xml version="1.0" encoding="UTF-8" ?>
<!-- CADENet on several hosts (cadenet_fastdds_profile): explicit peers {', '.join(addresses)}; shared memory
     {'on' if shared_memory else 'off'} between this host's processes; UDP between hosts. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>cadenet_shm</transport_id>
      <type>SHM</type>
      <segment_size>{int(segment_bytes)}</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>cadenet_udp</transport_id>
      <type>UDPv4</type>
      <maxInitialPeersRange>{INITIAL_PEERS_RANGE}</maxInitialPeersRange>
      <sendBufferSize>8388608</sendBufferSize>
      <receiveBufferSize>8388608</receiveBufferSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="cadenet_host" is_default_profile="true">
    <rtps>
      <userTransports>{transports}</userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>{INITIAL_ANNOUNCEMENTS}</count>
            <period><sec>0</sec><nanosec>{INITIAL_ANNOUNCEMENT_PERIOD_NS}</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
        <initialPeersList>
{locators}
        </initialPeersList>
      </builtin>
    </rtps>
  </participant>
</profiles>
"""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="cadenet_fastdds_profile", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--peers", required=True, help="comma-separated IPv4 addresses of every host")
    parser.add_argument("--no-shm", action="store_true", help="UDP only between this host's processes too")
    parser.add_argument("--segment-mb", type=int, default=SEGMENT_BYTES >> 20, help="shared-memory segment (32)")
    args = parser.parse_args(argv)
    try:
        sys.stdout.write(make_profile(args.peers.split(","), not args.no_shm, args.segment_mb << 20))
    except ValueError as error:
        print(f"cadenet_fastdds_profile: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
