"""
Where CADENet finds the read-only data it does not ship.

``$CADENET_SHARED``, else the ``shared/`` folder beside the repository (``../shared`` from its root).
"""
from __future__ import annotations

import os
import pathlib


def repository_root() -> pathlib.Path | None:
    """
    Return the repository's root when this file lives in its source tree, else None.

    It does with ``colcon build --symlink-install``, the project's build.
    """
    here = pathlib.Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "ros_ws").is_dir() and (parent / "Makefile").is_file():
            return parent
    return None


def repository_shared_dir() -> pathlib.Path | None:
    """Return ``<repository>/../shared`` when this file lives in the repository's source tree, else None."""
    root = repository_root()
    return None if root is None else root.parent / "shared"


def repository_data_dir() -> pathlib.Path | None:
    """Return ``<repository>/data`` (generated, never committed), or None outside the source tree."""
    root = repository_root()
    return None if root is None else root / "data"


def shared_dir() -> pathlib.Path:
    """``$CADENET_SHARED``, else ``../shared`` beside the repository, else ``../shared``."""
    if os.environ.get("CADENET_SHARED"):
        return pathlib.Path(os.environ["CADENET_SHARED"])
    return repository_shared_dir() or pathlib.Path("../shared")
