"""
The tracker's configuration: every field documented, ranged and changeable at run time, and the named presets.

``PRESETS["paper"]`` is the paper's KTT exactly; ``tuned`` (the node's default) and the others are documented at
:data:`PRESETS`. :func:`make_config` layers fields on top of a preset. The node has no preset parameter: a preset
is a parameter file (``config/presets/<name>.yaml``, written from :func:`preset_values`) layered over the node's
own, so that any value, a tuned one included, may be set on top of it. ROS-free.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

from cadenet_common.parameters import check_fields, parameter

UPDATED_BY_SAFETY = 1  # bit masks, as in cadenet_msgs/Track.updated_by


UPDATED_BY_QUALITY = 2


LATE_FUSION_MODES = ("ignore", "projection", "history")


CLASS_POLICIES = ("majority", "last")


CONFIRMATIONS = ("total", "streak")


STAMP_EPS = 1e-6  # s; two stamps closer than this are the same frame


MAX_PENDING = 64  # buffered late arrays; beyond this the oldest are dropped (a stalled safety stream)


SAME_BOX_PX = 1e-3  # px; a late box this close to a safety box of its stamp is that box republished


def _field(default, doc, range=None, choices=None):  # noqa: A002
    # every tracker field may change on a running node: the tracker reads its config at each update
    return parameter(default, doc, range, choices, dynamic=True)


@dataclass(frozen=True)
class TrackerConfig:
    """Every tracker parameter; the defaults are the tuned ones (``PRESETS`` has the others)."""

    iou_threshold: float = _field(0.4, "minimum IoU of a track-detection match (paper: 0.3)", (0.0, 1.0))
    min_hits: int = _field(1, "detections a track needs to be born; tentative tracks die at their first "
                              "miss (paper: 1)", (1, 100))
    max_age: int = _field(30, "missed frames after which a track dies, turned into time with the frame "
                              "period (paper: 3)", (0, 1000))
    frame_period: float = _field(0.0, "nominal s between frames for max_age and report_max_coast; 0 = the "
                                      "median of the recent stamp differences", (0.0, 10.0))
    confidence_alpha: float = _field(0.7, "weight of the new score in the smoothed confidence (paper: 0.7)",
                                     (0.0, 1.0))
    late_fusion: str = _field("history", "late quality detections: ignore, projection (the paper's k-step "
                                         "forward projection) or history (out-of-sequence update at the source "
                                         "stamp)", choices=LATE_FUSION_MODES)
    late_births: bool = _field(True, "may an unmatched late quality detection start a track (what only the quality "
                                     "stream found reaches the tracks: chosen on the even half's moving clips)")
    late_birth_min_score: float = _field(0.22, "with late_births: a quality-only detection (one no track took, none "
                                               "overlapping it now) from this score starts a track at its source "
                                               "stamp, brought forward through the camera motion since, and "
                                               "reported at once", (0.0, 1.0))
    low_score_min: float = _field(0.1, "ByteTrack's second stage: the safety stream's candidate boxes (below its "
                                       "detections' threshold, given to update as low_detections) from this "
                                       "score may keep a live track the detections left unmatched; they never "
                                       "start one; 1 = off", (0.0, 1.0))
    low_score_iou: float = _field(0.5, "minimum IoU of a track-candidate match (ByteTrack: 0.5)", (0.0, 1.0))
    history_duration: float = _field(1.0, "s of track history kept for late detections; older ones are "
                                          "dropped", (0.0, 60.0))
    late_grace: bool = _field(True, "while the quality stream is live, a track may go its quality lag longer "
                                    "without a detection before it dies or stops being reported (evidence "
                                    "for it may still be in flight)")
    quality_noise_scale: float = _field(1.0, "quality-stream measurement std as a multiple of the safety "
                                             "stream's", (0.01, 100.0))
    measurement_noise: float = _field(0.1, "measurement std of cx, cy and h, in box heights", (1e-4, 10.0))
    measurement_noise_aspect: float = _field(0.12, "measurement std of the aspect ratio", (1e-5, 10.0))
    process_noise_position: float = _field(0.1, "process noise of cx, cy, h, in box heights per sqrt(s)",
                                           (0.0, 100.0))
    process_noise_velocity: float = _field(0.2, "process noise of vcx, vcy, in box heights/s per sqrt(s)",
                                           (0.0, 100.0))
    process_noise_aspect: float = _field(0.2, "process noise of a (per sqrt(s)) and of va (per s^1.5)",
                                         (0.0, 100.0))
    initial_velocity_std: float = _field(1.5, "prior std of a new track's velocity, in box heights/s",
                                         (0.0, 1000.0))
    velocity_damping: float = _field(0.0, "1/s; a coasting track's velocity decays as exp(-damping * dt)",
                                     (0.0, 100.0))
    min_score: float = _field(0.0, "detections scoring below this are ignored", (0.0, 1.0))
    birth_min_score: float = _field(0.5, "an unmatched detection starts a track only from this score",
                                    (0.0, 1.0))
    second_stage_distance: float = _field(0.5, "second association stage on the leftovers: centre distance "
                                               "in track heights below which a pair matches; 0 = off",
                                          (0.0, 10.0))
    reupdate_after_gap: bool = _field(True, "on re-finding a track after missed frames, re-filter it along "
                                      "a straight virtual path from its last observation (OC-SORT)")
    class_aware: bool = _field(False, "match only detections of the track's class")
    class_policy: str = _field("majority", "track class: majority of the matched detections, or the last",
                               choices=CLASS_POLICIES)
    report_min_hits: int = _field(2, "hits before a track is reported (SORT's min_hits: 3)", (1, 100))
    confirmation: str = _field("total", "report_min_hits counts all hits (total) or, as SORT, the current "
                                        "run of consecutive frames (streak, with SORT's first-frames "
                                        "exception)", choices=CONFIRMATIONS)
    report_max_uncertainty: float = _field(0.1, "a coasting track is reported only while the std of its "
                                                "predicted centre is below this many box heights; 0 = off",
                                           (0.0, 10.0))
    report_max_coast: int = _field(0, "missed frames after which a live track is no longer reported "
                                      "(0 = only tracks updated at this stamp, as SORT; the quality lag is added "
                                      "while the quality stream is live)", (0, 1000))
    report_quality_confirmed: bool = _field(True, "while the quality stream is live, a coasting track it saw in "
                                                  "the newest frame it delivered is reported up to "
                                                  "report_max_coast, whatever its uncertainty (the late stream "
                                                  "confirms the object is there)")
    coast_max_quality_misses: int = _field(1, "while the quality stream is live, a coasting track is reported only "
                                              "if the quality stream missed it in at most this many of its newest "
                                              "frames in a row", (0, 1000))
    report_max_quality_misses: int = _field(2, "while the quality stream is live, a track it missed in this many of "
                                               "its newest frames in a row, the newest of them a frame where the "
                                               "safety stream detected it, is not reported, even when the safety "
                                               "stream updates it (most likely a false track; where both streams "
                                               "missed it, it was hidden, and a safety detection since says it is "
                                               "back); 0 = off", (0, 1000))
    report_min_visible: float = _field(0.8, "with the frame's size known (the safety array's width and height): a "
                                            "track no detection updated at this stamp (coasting, or carried from "
                                            "the late stream) is reported only while at least this share of its "
                                            "predicted box is inside the frame, cut to the frame (a prediction "
                                            "that has left the view is no detection in it; the track lives on); "
                                            "0 = off, boxes as predicted", (0.0, 1.0))
    camera_motion_compensation: bool = _field(True, "move every track by the camera motion of each frame (when "
                                                    "the input gives it) before association, and when late "
                                                    "corrections are brought forward (BoT-SORT's CMC)")
    camera_motion_scale: bool = _field(False, "also scale box heights by the camera motion's scale: right where the "
                                              "objects stand in the scene the camera moves through (pedestrians "
                                              "walked past), wrong for vehicles moving with the car, whose size the "
                                              "road's expansion under forward motion says nothing about")
    scene_start_min_score: float = _field(0.25, "in a scene's first frame (start, or after a scene change) "
                                                "detections from this score are born and reported at once; "
                                                "1 = never", (0.0, 1.0))

    def __post_init__(self):
        check_fields(self)


# The additions of issues 11 and 17, off in the presets that reproduce the paper and SORT: no camera motion, no scene
# start reports, no reporting by what the quality stream said.
_NO_EXTRAS = {"camera_motion_compensation": False, "scene_start_min_score": 1.0, "report_quality_confirmed": False,
              "coast_max_quality_misses": 1000, "report_max_quality_misses": 0,
              # and those of issue 17: no births from the late stream, no low-score second stage, boxes as predicted
              "late_births": False, "low_score_min": 1.0, "report_min_visible": 0.0}


PRESETS = {
    # The node's defaults. Tuned on MOT15 TUD-Campus + TUD-Stadtmitte (see benchmark_tracker), then, for the camera
    # of a car at its real rate (issue 17), the late births and what is reported chosen on moving-camera clips of
    # DAWN's even half by replaying one recorded graph run through the tracker (cadenet_evaluation.tracker_replay:
    # the highest tracks recall whose precision stays within 0.005 of the safety stream's): births from quality
    # boxes from 0.2, reported from 2 hits, only tracks updated at the stamp (plus the quality lag), and only while
    # 0.8 of a predicted box is inside the frame (report_min_visible; P / R 0.8044 / 0.5717, against 0.7997 / 0.5726
    # at 0.5, 0.8025 / 0.5721 at 0.7, 0.8054 / 0.5709 at 0.9, 0.7968 / 0.5722 off; the safety stream 0.8084 / 0.5138).
    # Then (issue 19) how long a track lives and how much a match must overlap, chosen on the two-stream MOT17 streams
    # calibrated on real detections (benchmark_tracker mot17, 3 seeds, camera motion as estimated), not on MOT15's
    # TUD pair: max_age 9 -> 30 frames (1 s at 30 fps, the peers' lost-track buffer), IoU 0.3 -> 0.4: IDF1 over the
    # four sequences 53.6 / 54.0 / 55.3 -> 62.1 / 62.4 / 63.4 (ignoring the late stream / on time / history k = 4),
    # MOTA +0.3 to +0.5; MOT17-05 (14 fps, moving) on time -1.1 IDF1. On the even clips the tracks' detection
    # scores barely move (recall +0.0580 -> +0.0602, precision -0.0048 -> -0.0067 against safety) and identities
    # hold longer (IDF1 64.4 -> 64.5, ID switches 119 -> 113).
    # Then, once a fused box equal to its safety box corroborates its track (issue 17's snow), the late births' score
    # chosen again by the same rule on a fresh even-half run of today's graph (evaluate_clips --split even --rates 10
    # --save-events --run clip_even_confirmed; tracker_replay --set late_birth_min_score=0.2,...,0.3): 0.2 -> 0.22,
    # P / R 0.8023 / 0.5817 -> 0.8043 / 0.5795 against the safety stream's 0.8084 / 0.5138 (0.24: 0.8086 / 0.5748).
    # Then, once only a quality miss that contradicts a safety detection suppresses a track (a track back from hiding
    # is no longer withheld while the lagging quality frames still show it hidden; issue 19's MOT17 streams: every
    # sequence better at k = 4), report_max_quality_misses chosen again by the same rule on that recording
    # (tracker_replay --set report_max_quality_misses=1,...,5): 3 -> 2, P / R 0.8059 / 0.5762 (3: 0.8018 / 0.5805,
    # precision 0.0066 below safety, outside the rule; 1: 0.8166 / 0.5651).
    "tuned": TrackerConfig(),
    # The tuned tracker with births gated by score instead of a confirmation delay: for a detector
    # whose scores separate true from false boxes as sharply as SORT's Faster R-CNN detections of
    # MOT15 (which all score >= 0.5, most true ones >= 0.97). Score thresholds are detector calibration.
    # MOT's ground truth keeps a person's whole box as it walks out of the frame: boxes as predicted.
    # Its late births (from 0.6, not 0.2) chosen on the calibrated MOT17 streams, which score as that detector does
    # (issue 19), not on the TUD pair it is named after and scored on: IDF1 over the four sequences (ignoring the
    # late stream / on time / history k = 4) 56.1 / 56.5 / 57.5 with the former values (max_age 9, IoU 0.3, late
    # births from 0.2; one seed), 64.1 / 64.5 / 66.2 with these (three seeds); births from 0.97 against 0.9 there:
    # 64.8 against 64.7 ignoring the late stream (one seed). The 0.97 itself was first chosen on the TUD pair.
    # Once only a contradicting quality miss suppresses a track, the late births chosen again on those streams (3 seeds,
    # k = 1..6): from 0.6 -> 0.8, IDF1 (ignoring / on time / k = 4) 64.1 / 65.2 / 66.7 -> 64.1 / 66.1 / 67.8, MOTA at
    # k = 4 71.2 both (0.9: the same within 0.1). Fewer on-time births of boxes a safety track holds: ID switches on
    # time 707 -> 546. Then coasting reports on those streams: report_max_coast 0 -> 2 frames (a person hidden for a
    # frame or two is still there; the tracker reported coasting tracks only within the quality lag): on time MOTA /
    # IDF1 67.7 / 66.1 -> 70.4 / 67.4, k = 4 71.2 / 67.8 -> 71.4 / 67.9 (3 frames: the same on time, ignoring the late
    # stream closer to the late method, worse than it on MOT17-04 at k = 1; 4 frames: worse at k = 4).
    "mot15": TrackerConfig(birth_min_score=0.97, report_min_hits=1, report_min_visible=0.0, late_birth_min_score=0.8,
                           report_max_coast=2),
    # Exactly the paper's KTT: SORT's rules with the paper's constants (IoU 0.3, born after 1 hit,
    # dead after 3 missed frames, alpha 0.7, k-step projection), every live track reported, every
    # extra off. The paper gives no noise values; those are the tuned ones.
    "paper": TrackerConfig(iou_threshold=0.3, max_age=3, late_fusion="projection", late_grace=False, report_min_hits=1,
                           confirmation="total", report_max_coast=3, report_max_uncertainty=0.0,
                           second_stage_distance=0.0,
                           velocity_damping=0.0, birth_min_score=0.0, min_score=0.0, class_aware=False,
                           reupdate_after_gap=False, **_NO_EXTRAS),
    # SORT's own lifecycle (max_age 1, min_hits 3 as a hit streak, only tracks updated this frame
    # reported, IoU 0.3), for comparison with SORT's published numbers.
    "sort": TrackerConfig(iou_threshold=0.3, max_age=1, report_min_hits=3, confirmation="streak", report_max_coast=0,
                          report_max_uncertainty=0.0,
                          late_fusion="projection", late_grace=False, second_stage_distance=0.0,
                          velocity_damping=0.0, birth_min_score=0.0, min_score=0.0, reupdate_after_gap=False,
                          **_NO_EXTRAS),
}


PRESET_DESCRIPTIONS = {
    "tuned": "the node's defaults (tuned on MOT15's TUD pair, then on moving clips of DAWN's even half and on the "
             "calibrated MOT17 streams)",
    "mot15": "tuned, with births gated by score: for detectors that score as sharply as SORT's Faster R-CNN "
             "detections of MOT15",
    "paper": "the paper's exact KTT: SORT's rules with the paper's constants (IoU 0.3, born after 1 hit, dead after 3 "
             "missed frames, alpha 0.7, k-step projection), every live track reported, every extra off",
    "sort": "SORT's own lifecycle (max_age 1, min_hits 3 as a hit streak, only tracks updated this frame reported), "
            "for comparison with SORT's published numbers",
}


def preset_values(preset: str) -> dict:
    """Return every field of ``preset``: what its parameter file sets (whatever the files below it set)."""
    return asdict(make_config(preset))


def describe_config(config: TrackerConfig) -> str:
    """Say what ``config`` is: the preset it equals, else the tuned defaults and the fields it changes."""
    for name, preset in PRESETS.items():
        if config == preset:
            return f"preset {name}"
    tuned = PRESETS["tuned"]
    changed = [f"{f.name}={getattr(config, f.name)!r}" for f in fields(TrackerConfig)
               if getattr(config, f.name) != getattr(tuned, f.name)]
    return "tuned, with " + ", ".join(changed)


def make_config(preset: str = "tuned", **overrides) -> TrackerConfig:
    if preset not in PRESETS:
        raise ValueError(f"unknown tracker preset {preset!r}; one of {sorted(PRESETS)}")
    return replace(PRESETS[preset], **overrides)
