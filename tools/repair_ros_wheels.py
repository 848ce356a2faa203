"""
Repair the one defect of the ROS 2 Jazzy wheels (see ../shared/docs/ros-jazzy-from-pypi.md).

The exported CMake targets under <prefix>/share/*/cmake/*.cmake name the wheel builder's
interpreter paths (/opt/python/cpXY-cpXY/...). CMake's generate step rejects them as
non-existent include paths, so a custom interface package cannot build. We rewrite them to
this interpreter's include directory and numpy's. Idempotent; prints how many files changed.
"""
import pathlib
import re
import sys
import sysconfig

import numpy

PYTHON_INCLUDE = re.compile(r"/opt/python/cp3\d+-cp3\d+/include/python3\.\d+")
NUMPY_INCLUDE = re.compile(
    r"/opt/python/cp3\d+-cp3\d+/lib/python3\.\d+/site-packages/numpy/(?:_core|core)/include")


def repair(prefix: pathlib.Path) -> int:
    changed = 0
    for path in sorted(prefix.glob("share/*/cmake/*.cmake")):
        text = path.read_text()
        if "/opt/python/" not in text:
            continue
        fixed = NUMPY_INCLUDE.sub(numpy.get_include(), text)
        fixed = PYTHON_INCLUDE.sub(sysconfig.get_paths()["include"], fixed)
        if fixed != text:
            path.write_text(fixed)
            changed += 1
    return changed


if __name__ == "__main__":
    root = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else sys.prefix)
    print(f"repair_ros_wheels: rewrote builder paths in {repair(root)} CMake files under {root}/share")
