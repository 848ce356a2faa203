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
unset (LOCALHOST would confine discovery to this machine). The profile is the one-host profile
(config/fastdds_profile.xml) with the peers added, so both have the same buffers and discovery settings.
"""
from __future__ import annotations

import argparse
import ipaddress
import pathlib
import sys
import xml.etree.ElementTree as ElementTree

from cadenet_bringup.graph_spec import package_share

SEGMENT_BYTES = 32 << 20
PROFILES_NAMESPACE = "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"


def one_host_profile() -> pathlib.Path:
    """Return the shipped one-host profile, the one source of the transports and discovery settings of both."""
    return package_share("cadenet_bringup") / "config" / "fastdds_profile.xml"


def _tag(path: str) -> str:
    return "/".join(f"{{{PROFILES_NAMESPACE}}}{part}" for part in path.split("/"))


def make_profile(peers, shared_memory: bool = True, segment_bytes: int = SEGMENT_BYTES,
                 base: pathlib.Path | None = None) -> str:
    """
    Return the profile XML of one host: the one-host profile (``base``) with explicit peers; ValueError on a bad peer.

    ``peers`` are IPv4 addresses. Everything else (buffers, the shared-memory queue, how far discovery reaches and
    how often a participant announces itself) is the one-host profile's, so the two cannot drift apart.
    """
    addresses = [str(ipaddress.IPv4Address(p.strip())) for p in peers if p.strip()]
    if not addresses:
        raise ValueError("at least one peer address is needed")
    ElementTree.register_namespace("", PROFILES_NAMESPACE)
    root = ElementTree.parse(base or one_host_profile()).getroot()
    shared = set()  # the shared-memory transports' ids
    for descriptor in root.iterfind(_tag("transport_descriptors/transport_descriptor")):
        if descriptor.findtext(_tag("type")) == "SHM":
            descriptor.find(_tag("segment_size")).text = str(int(segment_bytes))
            shared.add(descriptor.findtext(_tag("transport_id")))
    participant = root.find(_tag("participant"))
    participant.set("profile_name", "cadenet_host")
    transports = participant.find(_tag("rtps/userTransports"))
    if not shared_memory:
        for transport in list(transports):
            if transport.text in shared:
                transports.remove(transport)
    peers_list = ElementTree.SubElement(participant.find(_tag("rtps/builtin")), _tag("initialPeersList"))
    for address in addresses:
        locator = ElementTree.SubElement(peers_list, _tag("locator"))
        ElementTree.SubElement(ElementTree.SubElement(locator, _tag("udpv4")), _tag("address")).text = address
    ElementTree.indent(root, "  ")
    return ('<?xml version="1.0" encoding="UTF-8" ?>\n'
            f"<!-- CADENet on several hosts (cadenet_fastdds_profile): explicit peers {', '.join(addresses)}; shared "
            f"memory {'on' if shared_memory else 'off'} between this host's processes; UDP between hosts; the rest "
            f"as the one-host profile (cadenet_bringup/config/fastdds_profile.xml). -->\n"
            + ElementTree.tostring(root, encoding="unicode") + "\n")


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
