"""benchmark_tracker's verdict: the issue's bar per sequence, and each seed's own kept share beside the mean's."""
import math

import pytest

from cadenet_evaluation.benchmark_tracker import kept_share, mot17_verdict


def metrics(mota, idf1):
    return {"mota": mota, "idf1": idf1}


def test_kept_share_is_the_late_share_of_the_on_time_gain():
    assert kept_share(metrics(0, 0.55), metrics(0, 0.60), metrics(0, 0.40)) == pytest.approx(0.75)
    assert math.isnan(kept_share(metrics(0, 0.5), metrics(0, 0.4), metrics(0, 0.4)))  # no gain to keep


def test_verdict_on_the_mean_with_each_seeds_share():
    # Two seeds of one sequence at k = 4: shares 0.5 and 0.9; the mean tables give 0.7 (met), and a late method
    # worse than ignoring at another k fails the bar whatever the share.
    per_seed = {
        "ignore": [{"S": metrics(0.5, 0.40)}, {"S": metrics(0.5, 0.40)}],
        "on time (k=0)": [{"S": metrics(0.8, 0.60)}, {"S": metrics(0.8, 0.60)}],
        "history k=4": [{"S": metrics(0.6, 0.50)}, {"S": metrics(0.6, 0.58)}],
    }
    results = {"S": {"ignore": metrics(0.5, 0.40), "on time (k=0)": metrics(0.8, 0.60),
                     "history k=4": metrics(0.6, 0.54), "history k=5": metrics(0.49, 0.45)}}
    verdict = mot17_verdict(results, ["S"], [4], 1, "history", per_seed)["S"]
    assert verdict["per_k"][4]["kept_idf1_gain"] == pytest.approx(0.7)
    assert verdict["met"]
    assert verdict["kept_per_seed"] == pytest.approx([0.5, 0.9])
    worse = mot17_verdict(results, ["S"], [4, 5], 1, "history", per_seed)["S"]
    assert not worse["per_k"][5]["not_worse"] and not worse["met"]
