"""
Fast offline detection for the standard weight downloads (torchvision, open_clip/Hugging Face).

Both libraries retry a failed download for tens of seconds (huggingface_hub: ~46 s measured here
with no DNS). The experience stream only needs to know "can I download?" once, so it probes the
host with one short TCP connect and, when that fails, tells huggingface_hub to use its local
cache only, which fails in milliseconds when the file is not there.
"""
from __future__ import annotations

import contextlib
import os
import socket
import urllib.parse

HF_ENDPOINT_DEFAULT = "https://huggingface.co"


def host_reachable(url: str, timeout: float = 2.0) -> tuple[bool, str]:
    """(reachable, reason) for the host of ``url``, by one TCP connect of at most ``timeout`` s."""
    parsed = urllib.parse.urlparse(url)
    host = parsed.hostname or url
    port = parsed.port or (443 if parsed.scheme != "http" else 80)
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True, f"{host}:{port} reachable"
    except OSError as error:
        return False, f"{host}:{port} unreachable ({error})"


def hugging_face_endpoint() -> str:
    return os.environ.get("HF_ENDPOINT", HF_ENDPOINT_DEFAULT)


@contextlib.contextmanager
def hugging_face_offline(enabled: bool):
    """Within the block, huggingface_hub serves from its cache only (no retries) if ``enabled``."""
    if not enabled:
        yield
        return
    try:
        from huggingface_hub import constants
    except ImportError:  # open_clip then downloads by URL; nothing to switch
        yield
        return
    previous = constants.HF_HUB_OFFLINE
    constants.HF_HUB_OFFLINE = True
    try:
        yield
    finally:
        constants.HF_HUB_OFFLINE = previous
