"""make_bag's held-out split and the player's pacing helpers."""
import json

import numpy as np
import pytest

from cadenet_bag.bagio import image_cdr
from cadenet_common.cdr import header_stamp_ns
from cadenet_common.shared_data import shared_dir
from cadenet_datasets.dawn import iter_samples, split_samples

DAWN = shared_dir() / "dawn"


def test_the_player_reads_the_header_stamp_of_a_bag_frame_without_deserialising_it():
    stamp = 1_700_000_123_456_789_000
    data = image_cdr(np.zeros((4, 6, 3), np.uint8), stamp, "camera")
    assert header_stamp_ns(data) == stamp
    assert header_stamp_ns(b"\x00\x01") is None  # too short to hold a header
    assert header_stamp_ns(b"\x07" * 16) is None  # not CDR


@pytest.mark.skipif(not DAWN.is_dir(), reason=f"needs DAWN ({DAWN})")
def test_make_bag_writes_one_half_of_each_condition(tmp_path):
    from cadenet_bag.make_bag import main as make_bag

    assert make_bag([str(DAWN), str(tmp_path / "odd"), "--split", "odd", "--per-condition", "4"]) == 0
    names = json.loads((tmp_path / "odd" / "cadenet_manifest.json").read_text())["names"]
    samples = list(iter_samples(DAWN))
    first = [s for c in ("fog", "rain", "sand", "snow") for s in [x for x in samples if x.condition == c][:4]]
    assert names == [s.name for s in split_samples(first, "odd")] and len(names) == 8
    even = {s.name for s in split_samples(iter_samples(DAWN), "even")}
    assert not even & set(names), "a held-out frame must never be a tuning image"
