"""
The soak's short version: two minutes of the whole graph on a looping DAWN bag, every kind of fault at least once.

``make soak`` runs cadenet_soak for 30 minutes; here it runs 2 minutes at a fault every 6 s on average (shorter
pauses than the defaults), on a 2 fps bag in the test's private domain. What the soak exists to catch is asserted
exactly: a committed scene-database row lost after the restarts and the full disk (none), a node that dies by itself
(on the bad frames, say: no unplanned restart), a killed node that never comes back, the safety stream not answering
again after the player's restart, nor ever pausing for 20 s but while the player is stopped (the frames come every
0.5 s). What depends on the machine's load gets bounds that hold on a busy 2-core machine and still catch a fault: a
killed node may take 300 s to come back (the quality node's restart took 173 s in one such run, 233 s in a 10-minute
soak, while other jobs loaded the machine); the safety stream must answer 80 % of the frames (the soak's goal is
99 %: with the load average at 20 on this 2-core machine the graph took 275 s to come up and the safety node answered
90 % of a 2 fps bag, its inference at 171 ms a frame instead of 42 in another such run); memory may grow by 200 MB
in one incarnation (the soak's goal, 50 MB over 30 minutes, needs the long warm-up: two minutes hold little more
than one; a node keeping a copy of every frame grows by hundreds of MB in two minutes).
"""
import json
import subprocess
import sys

import pytest

from cadenet_bag.make_bag import main as make_bag
from cadenet_common.shared_data import shared_dir
from cadenet_testing import offline_model_dir

pytestmark = pytest.mark.system
DAWN = shared_dir() / "dawn"
MODEL = offline_model_dir()
FRAMES, FPS = 40, 2.0  # a 20 s loop
KINDS = ("kill_quality", "kill_experience", "player_stop", "bad_frames", "disk_full")
ANSWERED_UNDER_LOAD = 0.80
LONGEST_SAFETY_GAP_S = 20.0
GROWTH_IN_TWO_MINUTES_MB = 200.0


@pytest.mark.timeout(1500)
@pytest.mark.skipif(not (DAWN.is_dir() and MODEL.is_dir()), reason=f"needs DAWN ({DAWN}) and YOLO11n ({MODEL})")
def test_two_minute_soak_with_every_kind_of_fault_loses_nothing_and_every_node_comes_back(ros_env, tmp_path):
    bag, results = tmp_path / "bag", tmp_path / "results"
    assert make_bag([str(DAWN), str(bag), "--limit", str(FRAMES), "--rate", str(FPS)]) == 0
    soak = subprocess.run([sys.executable, "-m", "cadenet_evaluation.soak", "--minutes", "2", "--fault-interval", "6",
                           "--player-pause", "5", "--disk-full-seconds", "8", "--back-within", "300", "--seed", "1",
                           "--bag", str(bag), "--dawn", str(DAWN), "--data", str(tmp_path / "data"),
                           "--results", str(results)],
                          env=ros_env, capture_output=True, text=True, timeout=1400)
    output = soak.stdout[-6000:] + soak.stderr[-3000:]
    assert soak.returncode in (0, 1) and (results / "soak.json").is_file(), output  # 1: a goal missed, see below
    report = json.loads((results / "soak.json").read_text())
    goals = report["goals"]
    assert all(report["fault_counts"][kind] >= 1 for kind in KINDS), f"{report['fault_counts']}\n{output}"
    assert goals["ran_to_the_end"]["met"], output
    assert goals["back_after_faults"]["met"], output
    assert goals["unplanned_restarts"]["met"], output
    assert all(report["restarts"][name]["restarts"] >= 1 for name in ("quality_node", "experience_node")), output
    assert report["sed"]["rows_lost"] == 0 and report["sed"]["integrity"] == "ok", output
    assert report["sed"]["rows_final"] >= report["sed"]["rows_initial"] > 0, output
    assert report["errors"]["safety_node"].get("bad_image", 0) >= 1, f"no bad frame reached the safety node\n{output}"
    assert goals["safety_answered"]["value"] >= ANSWERED_UNDER_LOAD, output
    assert report["safety_longest_gap_s"] < LONGEST_SAFETY_GAP_S, output
    growth = goals["memory_growth_mb"]["value"]
    assert growth["safety_node"] is not None and growth["tracker_node"] is not None, output
    assert all(g is None or g < GROWTH_IN_TWO_MINUTES_MB for g in growth.values()), output
    assert (results / "soak.png").is_file() and (results / "soak_table.txt").is_file()
    print((results / "soak_table.txt").read_text())
