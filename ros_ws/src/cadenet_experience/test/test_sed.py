"""The Scene Embedding Database: round trip, crash safety (SIGKILL), the eviction rule."""
import math
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest

from cadenet_experience.sed import eviction_victims, SceneEmbeddingDatabase, SceneEntry, SedError

DIMENSION = 16


def unit(rng, dimension=DIMENSION):
    vector = rng.standard_normal(dimension).astype(np.float32)
    return vector / np.linalg.norm(vector)


def entry(rng, condition="fog", **fields):
    return SceneEntry(embedding=unit(rng), condition=condition, condition_source=3, **fields)


def open_sed(path, max_entries=1000, backbone="test_backbone", dimension=DIMENSION, **kwargs):
    return SceneEmbeddingDatabase(path, backbone, dimension, max_entries=max_entries, **kwargs)


def test_round_trip_keeps_every_field_and_the_matrix(tmp_path):
    rng = np.random.default_rng(0)
    path = tmp_path / "sed.sqlite3"
    database = open_sed(path)
    stored = [entry(rng, "fog", filter_name="dark_channel_dehaze", filter_parameters={"alpha": 0.7, "patch": 15},
                    confidence_delta=0.12, delta_f1=0.05, severity=0.4, stamp=12.5, origin="dawn:Fog/a.jpg"),
              entry(rng, "snow", filter_name="clahe_lab", filter_parameters={"clip_limit": 2.0},
                    confidence_delta=-0.02)]
    ids = database.append_many(stored)
    assert ids[1] > ids[0]
    database.close()

    reopened = open_sed(path)
    assert len(reopened) == 2
    assert reopened.count_by_condition() == {"fog": 1, "snow": 1}
    first = reopened.entry(ids[0])
    assert first.condition == "fog" and first.condition_source == 3
    assert first.filter_name == "dark_channel_dehaze"
    assert first.filter_parameters == {"alpha": 0.7, "patch": 15.0}
    assert first.confidence_delta == pytest.approx(0.12) and first.delta_f1 == pytest.approx(0.05)
    assert first.severity == pytest.approx(0.4) and first.stamp == pytest.approx(12.5)
    assert first.origin == "dawn:Fog/a.jpg" and first.backbone == "test_backbone"
    assert first.created_at > 0
    np.testing.assert_array_equal(first.embedding, stored[0].embedding)
    second = reopened.entry(ids[1])
    assert math.isnan(second.delta_f1) and math.isnan(second.severity)
    assert second.quality == pytest.approx(-0.02)  # delta-F1 unknown: the proxy signal serves
    # the in-memory matrix and metadata match the file
    slots = reopened.slots_of(ids)
    np.testing.assert_array_equal(reopened.index.vectors[slots], np.stack([e.embedding for e in stored]))
    assert list(reopened.conditions[slots]) == ["fog", "snow"]
    assert reopened.quality[slots] == pytest.approx([0.05, -0.02])
    with sqlite3.connect(path) as connection:
        assert connection.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    reopened.close()


def test_rows_of_another_backbone_are_kept_but_not_loaded(tmp_path):
    rng = np.random.default_rng(1)
    path = tmp_path / "sed.sqlite3"
    database = open_sed(path)
    database.append(entry(rng))
    database.close()
    other = open_sed(path, backbone="resnet50", dimension=8)
    assert len(other) == 0 and other.other_backbone_rows == 1
    with pytest.raises(ValueError, match="8-d"):
        other.append(entry(rng))  # a 16-d vector into the 8-d SED
    other.close()


def test_bad_entries_are_rejected_and_change_nothing(tmp_path):
    rng = np.random.default_rng(2)
    database = open_sed(tmp_path / "sed.sqlite3")
    bad = entry(rng)
    bad.embedding[0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        database.append(bad)
    with pytest.raises(ValueError, match="condition"):
        database.append(entry(rng, condition=""))
    assert len(database) == 0
    database.close()


def test_a_file_that_is_not_sqlite_gives_a_clear_error(tmp_path):
    path = tmp_path / "sed.sqlite3"
    path.write_bytes(b"this is not a database" * 100)
    with pytest.raises(SedError, match="cannot be used as an SQLite database"):
        open_sed(path)


WRITER = r"""
import sys
import numpy as np
from cadenet_experience.sed import SceneEmbeddingDatabase, SceneEntry
database = SceneEmbeddingDatabase(sys.argv[1], "test_backbone", 16, max_entries=100000, synchronous=sys.argv[2])
rng = np.random.default_rng(0)
while True:
    vector = rng.standard_normal(16).astype(np.float32)
    new_id = database.append(SceneEntry(vector / np.linalg.norm(vector), "rain", 2, "morphological_derain",
                                        {"gamma": 1.2}, confidence_delta=0.01))
    print(new_id, flush=True)  # printed only after COMMIT returned
"""


@pytest.mark.parametrize("synchronous", ["FULL", "NORMAL"])
def test_sigkill_mid_stream_loses_no_committed_row(tmp_path, synchronous):
    path = tmp_path / "sed.sqlite3"
    writer = subprocess.Popen([sys.executable, "-c", WRITER, str(path), synchronous], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
    reported = []
    deadline = time.monotonic() + 60
    try:
        while len(reported) < 40 and time.monotonic() < deadline:
            line = writer.stdout.readline()
            if not line:
                break
            reported.append(int(line))
        assert len(reported) >= 40, f"writer reported only {reported}: {writer.stderr.read() if writer.poll() else ''}"
        writer.send_signal(signal.SIGKILL)  # mid-stream: it is committing the next rows right now
        writer.wait(10)
    finally:
        if writer.poll() is None:
            writer.kill()
    # Lines still in the pipe were committed too: read them before checking.
    reported += [int(line) for line in writer.stdout.read().split()]
    assert writer.returncode == -signal.SIGKILL
    database = open_sed(path)
    assert database.integrity_check() == "ok"
    present = set(database.ids_in_memory())
    missing = sorted(set(reported) - present)
    assert not missing, f"committed rows lost after SIGKILL: {missing}"
    assert len(present) >= len(reported)
    database.close()


def test_eviction_victims_take_the_oldest_of_the_most_populated_condition():
    buckets = {"fog": [1, 2, 3, 7], "rain": [4, 5], "snow": [6]}
    # full at 7: a snow entry arrives -> fog (4 entries) loses its oldest
    assert eviction_victims(buckets, ["snow"], 7) == [1]
    # three snow arrivals: fog shrinks to 2, then snow (1 stored + 2 arrived = 3) is the largest
    assert eviction_victims(buckets, ["snow", "snow", "snow"], 7) == [1, 2, 6]
    # a tie between fog and rain (2 each) goes to the condition whose oldest entry is older
    assert eviction_victims({"fog": [5, 6], "rain": [3, 4]}, ["snow"], 4) == [3]
    # room left: nothing to evict
    assert eviction_victims(buckets, ["fog"], 100) == []
    # the cap lowered below the content: evict down to it
    assert eviction_victims(buckets, [], 5) == [1, 2]


def test_database_applies_the_eviction_rule_durably(tmp_path):
    rng = np.random.default_rng(3)
    path = tmp_path / "sed.sqlite3"
    database = open_sed(path, max_entries=6)
    fog_ids = [database.append(entry(rng, "fog")) for _ in range(4)]
    snow_ids = [database.append(entry(rng, "snow")) for _ in range(2)]
    new_id = database.append(entry(rng, "snow"))
    assert database.count_by_condition() == {"fog": 3, "snow": 3}
    assert fog_ids[0] not in database.ids_in_memory()
    assert new_id > max(snow_ids)  # ids are never reused: id order stays age order
    assert database.evicted == 1
    database.close()
    reopened = open_sed(path, max_entries=6)
    assert sorted(reopened.ids_in_memory()) == sorted(fog_ids[1:] + snow_ids + [new_id])
    reopened.close()
    # lowering the cap evicts on load, by the same rule, and deletes from the file
    smaller = open_sed(path, max_entries=4)
    assert smaller.count_by_condition() == {"fog": 2, "snow": 2}
    assert set(smaller.ids_in_memory()) == {fog_ids[2], fog_ids[3], snow_ids[1], new_id}
    smaller.close()
    with sqlite3.connect(path) as connection:
        assert connection.execute("SELECT COUNT(*) FROM scenes").fetchone()[0] == 4


def test_freed_slots_are_reused_and_searches_never_return_evicted_entries(tmp_path):
    rng = np.random.default_rng(4)
    database = open_sed(tmp_path / "sed.sqlite3", max_entries=3)
    first = entry(rng, "fog")
    first_id = database.append(first)
    for _ in range(3):
        database.append(entry(rng, "fog"))
    assert len(database) == 3 and database.index.used == 3
    slots, _ = database.index.search(first.embedding, 3)
    assert first_id not in database.ids[slots].tolist()
    database.close()
