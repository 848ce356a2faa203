"""The soak's pieces without a graph: memory growth, rows lost, the malformed frames, the rlimit full disk."""
import sqlite3
import subprocess
import sys

import numpy as np
import pytest

from cadenet_common.image_conversion import check_image, ImageConversionError
from cadenet_evaluation.soak import BAD_FRAME_KINDS, bad_image, build_parser, FAULT_KINDS, FullDisk, growth_of, \
    longest_gap, rows_lost, sed_rows


def test_growth_is_late_minus_early_median_after_the_warm_up_and_ignores_spikes():
    times = np.arange(0.0, 300.0, 3.0)
    rss = np.where(times < 60.0, 100.0 + times, 500.0 + times * 0.1)  # loading (left out), then 0.1 MB/s
    rss[50] += 400.0  # one sample's spike moves neither median
    growth = growth_of(times, rss, warm_from=60.0)
    span = times[times >= 60.0]
    expected = np.median(500 + span[-(len(span) // 3):] * 0.1) - np.median(500 + span[:len(span) // 3] * 0.1)
    assert growth["growth_mb"] == pytest.approx(expected, abs=0.01)
    assert growth["slope_mb_per_min"] == pytest.approx(6.0, abs=0.01)
    assert growth["samples"] == len(span)


def test_an_incarnation_too_short_after_its_warm_up_is_not_measured():
    times = np.arange(0.0, 30.0, 3.0)
    assert growth_of(times, np.full(len(times), 100.0), warm_from=15.0) is None


def test_a_row_seen_committed_and_missing_at_the_end_is_lost_unless_evicted():
    initial, observed, final = {1, 2, 3}, {4, 5}, {1, 2, 3, 5}
    lost = rows_lost(initial, observed, final, feedback_gained=1, appended_reported=2, evicted=0)
    assert lost["rows_lost"] == 1 and lost["missing_ids"] == [4]
    assert rows_lost(initial, observed, final, feedback_gained=1, appended_reported=2, evicted=1)["rows_lost"] == 0


def test_rows_the_node_reports_appended_beyond_those_the_file_gained_are_lost():
    ids = {1, 2}
    assert rows_lost(ids, ids, ids, feedback_gained=3, appended_reported=5, evicted=0)["rows_lost"] == 2
    assert rows_lost(ids, ids, ids, feedback_gained=5, appended_reported=5, evicted=0)["rows_lost"] == 0


def test_the_longest_safety_gap_leaves_out_the_players_stops_only():
    arrivals = [0.0, 0.5, 1.0, 9.0, 9.5, 20.0, 20.5]  # 8 s without answers, then 10.5 s over a player stop
    assert longest_gap(arrivals, [(12.0, 20.0)]) == 8.0
    assert longest_gap(arrivals, []) == 10.5
    assert longest_gap([1.0], []) is None


@pytest.mark.parametrize("kind", BAD_FRAME_KINDS)
def test_every_bad_frame_is_rejected_by_the_nodes_image_check(kind):
    frame = bad_image(kind, 7)
    with pytest.raises(ImageConversionError):
        check_image(frame)
    assert (frame.header.stamp.sec, frame.header.stamp.nanosec) == (1, 7)  # far from any bag's frame stamps


def test_sed_rows_reads_committed_rows_and_tells_a_failed_read(tmp_path):
    path = tmp_path / "sed.sqlite3"
    with sqlite3.connect(path) as connection:
        connection.execute("CREATE TABLE scenes (id INTEGER PRIMARY KEY, origin TEXT)")
        connection.executemany("INSERT INTO scenes VALUES (?, ?)", [(1, "dawn:a.jpg"), (2, "feedback")])
    assert sed_rows(path) == {1: "dawn:a.jpg", 2: "feedback"}
    assert sed_rows(tmp_path / "absent.sqlite3") is None


def test_the_defaults_are_the_issues_and_every_fault_kind_is_known():
    args = build_parser().parse_args([])
    assert args.minutes == 30.0 and args.rate == 1.0
    assert set(FAULT_KINDS) == {"kill_quality", "kill_experience", "player_stop", "bad_frames", "disk_full"}


WRITER = """
import sqlite3, sys
connection = sqlite3.connect(sys.argv[1])
connection.execute("PRAGMA journal_mode=WAL")
connection.execute("CREATE TABLE IF NOT EXISTS scenes (id INTEGER PRIMARY KEY, origin TEXT, embedding BLOB)")
connection.commit()
print("ready", flush=True)
for _ in sys.stdin:
    try:
        connection.execute("INSERT INTO scenes (origin, embedding) VALUES ('feedback', ?)", (bytes(3000),))
        connection.commit()
        print("ok", flush=True)
    except sqlite3.Error as error:
        print(f"failed: {error}", flush=True)
"""


def test_the_rlimit_fallback_makes_a_processs_sqlite_writes_fail_and_loses_no_committed_row(tmp_path):
    disk = FullDisk("rlimit", tmp_path)
    path = disk.folder / "sed.sqlite3"
    writer = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True, bufsize=1)

    def append() -> str:
        writer.stdin.write("append\n")
        writer.stdin.flush()
        return writer.stdout.readline().strip()

    try:
        assert writer.stdout.readline().strip() == "ready"
        assert [append(), append()] == ["ok", "ok"]
        disk.fill(writer.pid)
        assert append().startswith("failed")
        disk.free()
        assert append() == "ok"
    finally:
        writer.stdin.close()
        writer.wait(timeout=10)
        disk.close()
    assert sorted(sed_rows(path)) == [1, 2, 3]
