"""
peer_comparison: the KTT's tables beside the trackers people use, and the verdict against the best of them.

The peers (:mod:`cadenet_evaluation.peer_trackers`: SORT, ByteTrack, OC-SORT, BoT-SORT from Roboflow's
``trackers``, library defaults) get exactly the detections the KTT gets and are scored with the same
motmetrics accumulation (IoU >= 0.5), per sequence and over all of them.

The verdict is per sequence (a mean hides the sequence that fails), against the best peer on each metric:
the KTT's MOTA and IDF1 are compared with the highest MOTA and the highest IDF1 any peer reached there (not
one peer's pair), and its identity switches with those of the peer of the highest IDF1.
"""
from __future__ import annotations

from typing import Callable

from cadenet_evaluation import peer_trackers

OVERALL = "OVERALL"  # motmetrics' aggregate row


def peers_available() -> str:
    """Return '' when the peers can run here, else why not (the runs are then skipped, with that reason)."""
    try:
        peer_trackers.import_trackers()
    except ImportError as error:
        return str(error)
    return ""


def score_peers(sequences: list, detections_of: Callable, score_hypotheses: Callable, progress=None) -> dict:
    """
    Return {peer: {sequence name or OVERALL: {metric: value}}}.

    ``detections_of(sequence)`` gives what the peers are fed (frame -> Detections); ``score_hypotheses(sequences,
    hypotheses per sequence)`` scores as the KTT's rows are scored.
    """
    out = {}
    for name in peer_trackers.PEERS:
        hypotheses = [peer_trackers.run_peer(name, detections_of(sequence), sequence.fps, sequence.frames)
                      for sequence in sequences]
        out[name] = score_hypotheses(sequences, hypotheses)
        if progress is not None:
            progress.update()
    return out


def best_peer(peers: dict, row: str) -> dict:
    """Return the best peer values of ``row``: the highest MOTA, the highest IDF1, and that IDF1 peer's switches."""
    by_idf1 = max(peers, key=lambda name: (peers[name][row]["idf1"], peers[name][row]["mota"]))
    by_mota = max(peers, key=lambda name: peers[name][row]["mota"])
    return {"mota": peers[by_mota][row]["mota"], "mota_peer": by_mota,
            "idf1": peers[by_idf1][row]["idf1"], "idf1_peer": by_idf1,
            "num_switches": peers[by_idf1][row]["num_switches"]}


def peer_verdict(ours: dict, peers: dict, rows: list, idf1_margin: float = 0.0, mota_margin: float = 0.0,
                 switches: bool = True, strict: bool = False) -> dict:
    """
    Return {row: {ours, best, met}}: the KTT's MOTA >= best + ``mota_margin``, IDF1 >= best + ``idf1_margin``.

    ``strict``: ahead (>) rather than level (>=). ``switches``: also no more identity switches than the peer of
    the highest IDF1.
    """
    verdict = {}
    for row in rows:
        best = best_peer(peers, row)
        mine = ours[row]

        def beats(value: float, bar: float) -> bool:
            return value > bar if strict else value >= bar - 1e-9

        checks = {"mota": beats(mine["mota"], best["mota"] + mota_margin),
                  "idf1": beats(mine["idf1"], best["idf1"] + idf1_margin)}
        if switches:
            checks["num_switches"] = mine["num_switches"] <= best["num_switches"]
        verdict[row] = {"ours": {m: mine[m] for m in ("mota", "idf1", "num_switches")}, "best": best,
                        "checks": checks, "met": all(checks.values())}
    return verdict


def print_peer_verdict(title: str, verdict: dict, rule: str, overall: str = "both") -> None:
    """Print one line per row: the KTT against the best peer, metric by metric."""
    print(f"\n{title}: {rule}")
    width = max([12] + [len(row) + 2 for row in verdict])
    for row, item in verdict.items():
        ours, best, checks = item["ours"], item["best"], item["checks"]
        cells = [f"MOTA {100 * ours['mota']:.1f} vs {100 * best['mota']:.1f} ({best['mota_peer']})"
                 f"{'' if checks['mota'] else ' !'}",
                 f"IDF1 {100 * ours['idf1']:.1f} vs {100 * best['idf1']:.1f} ({best['idf1_peer']})"
                 f"{'' if checks['idf1'] else ' !'}"]
        if "num_switches" in checks:
            cells.append(f"IDsw {int(ours['num_switches'])} vs {int(best['num_switches'])}"
                         f"{'' if checks['num_switches'] else ' !'}")
        label = overall if row == OVERALL else row
        print(f"  {label:<{width}}" + ", ".join(cells) + f": {'MET' if item['met'] else 'MISSED'}")
