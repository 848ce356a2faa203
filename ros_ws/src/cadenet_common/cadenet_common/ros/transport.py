"""What the DDS transport of this process can carry whole: the Fast DDS shared-memory segment size."""
from __future__ import annotations

import os
import pathlib
import xml.etree.ElementTree as ElementTree

_NAMESPACE = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"


def shared_memory_segment_bytes(profile: str | os.PathLike | None = None) -> int | None:
    """
    Return the shared-memory segment size of the Fast DDS profile in use, or None if unknown.

    The profile is ``FASTRTPS_DEFAULT_PROFILES_FILE`` (setup.sh sets the project's). A message
    larger than the segment cannot go through shared memory: Fast DDS sends it as UDP fragments,
    and a best-effort frame of that size is easily lost.
    """
    path = profile or os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE")
    if not path or not pathlib.Path(path).is_file():
        return None
    try:
        root = ElementTree.parse(path).getroot()
    except ElementTree.ParseError:
        return None
    sizes = [element.findtext(f"{_NAMESPACE}segment_size") or element.findtext("segment_size")
             for element in root.iter() if element.tag.endswith("transport_descriptor")
             and (element.findtext(f"{_NAMESPACE}type") or element.findtext("type")) == "SHM"]
    sizes = [int(s) for s in sizes if s and s.strip().isdigit()]
    return max(sizes) if sizes else None
