"""The paper's numbers, the goals, the CAPE variants and the routing modes the DAWN evaluation compares."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

from cadenet_datasets import scoring
from cadenet_quality.cape import DEFAULT_ROUTING, TUNED_ALTERNATIVES, TUNED_ROUTING

TABLE_ORDER = ("snow", "rain", "sand", "fog")  # the paper's Table II row order

# The paper's Table II (YOLOv11m, 1,327 images, fog N = 600): per-condition macro F1 and flags.
PAPER_TABLE_II = {
    "snow": {"n": 204, "c1": 0.750, "c2": 0.773, "delta": 0.023, "flags": (103, 59, 42)},
    "rain": {"n": 200, "c1": 0.732, "c2": 0.736, "delta": 0.004, "flags": (102, 47, 51)},
    "sand": {"n": 323, "c1": 0.716, "c2": 0.716, "delta": 0.000, "flags": (170, 72, 81)},
    "fog": {"n": 600, "c1": 0.699, "c2": 0.692, "delta": -0.008, "flags": (270, 156, 174)},
    "all": {"n": 1327, "c1": 0.716, "c2": 0.717, "delta": 0.001, "flags": (645, 334, 348)},
}
PAPER_MICRO = {"delta_recall": 0.0103, "delta_tp": 101, "c1_f1": 0.7020, "c2_f1": 0.7015,
               "c1_macro_f1": 0.7160, "c2_macro_f1": 0.7166}
# The goals for our system (end-to-end routing, offline YOLO11n).
GOALS = {"micro_delta_recall": 0.05, "macro_delta_f1": 0.03, "min_condition_delta_f1": 0.0,
         "fog_delta_f1": 0.05, "fused_precision_drop": 0.01}


# --------------------------------------------------------------------------- CAPE variants, modes

@dataclass(frozen=True)
class CapeVariant:
    """
    The CAPE filter and parameter overrides of each condition.

    ``{condition: (filter, {name: value})}``; a condition not listed gets ``identity``.
    """

    name: str
    description: str
    routes: Mapping[str, tuple[str, Mapping[str, float]]]

    @classmethod
    def from_routing(cls, name: str, description: str, routing: Mapping[str, str] = DEFAULT_ROUTING,
                     params: Mapping[str, Mapping[str, float]] | None = None) -> "CapeVariant":
        """From a cape routing (condition -> filter) and overrides per filter."""
        return cls(name, description, {c: (f, dict((params or {}).get(f, {}))) for c, f in routing.items()})

    def route(self, condition: str) -> tuple[str, dict]:
        name, params = self.routes.get(condition, ("identity", {}))
        return name, dict(params)


_PAPER_DCP = {"guided_filter": 0, "brightness_gate": 0}
VARIANTS: dict[str, CapeVariant] = {v.name: v for v in (
    CapeVariant.from_routing("paper", "the paper's CAPE: DCP without guided filter or brightness gate",
                             params={"dark_channel_dehaze": _PAPER_DCP}),
    CapeVariant.from_routing("project", "the project's defaults: DCP with guided-filter T and night brightness gate"),
    CapeVariant.from_routing("no_guided", "project CAPE, guided filter off",
                             params={"dark_channel_dehaze": {"guided_filter": 0}}),
    CapeVariant.from_routing("no_gate", "project CAPE, brightness gate off",
                             params={"dark_channel_dehaze": {"brightness_gate": 0}}),
    CapeVariant.from_routing("tuned", "cape.TUNED_ROUTING (chosen by --tune on the even half)", TUNED_ROUTING),
    # --tune's alternatives: per condition the best candidate of another filter than the tuned one
    CapeVariant("tuned_alternative", "the best --tune candidate of another filter, per condition",
                dict(TUNED_ALTERNATIVES)),
)}

# --tune: the candidates every condition is tried with (GT routing, even-index half only); the
# rule: per condition the candidate with the largest macro dF1, identity unless it gains more than
# half the flag deadband. The result is cape.TUNED_ROUTING.
TUNING_CANDIDATES: dict[str, tuple[str, dict]] = {
    "derain": ("morphological_derain", {}),
    "dcp_paper": ("dark_channel_dehaze", dict(_PAPER_DCP)),
    "dcp_project": ("dark_channel_dehaze", {}),
    "dcp_strong": ("dark_channel_dehaze", {"alpha_base": 0.7}),
    "clahe_1.5": ("clahe_lab", {"clahe_clip": 1.5}),
    "clahe_2": ("clahe_lab", {}),
    "clahe_3": ("clahe_lab", {"clahe_clip": 3.0}),
}
TUNING_MIN_GAIN = scoring.DEADBAND / 2


LABEL_SOURCES = ("gt", "wem", "experience", "experience_no_duplicates", "wem_experience")
# the experience label variant each label source needs (see load_experience_labels)
EXPERIENCE_VARIANT = {"experience": "knn", "experience_no_duplicates": "knn_no_duplicates", "wem_experience": "knn"}


CHOICES = ("none", "confidence_delta")


@dataclass(frozen=True)
class RoutingMode:
    """
    Where CAPE's condition comes from (``label_source``).

    which CAPE variant runs, and, with ``choice="confidence_delta"``, the test-time choice among ``variant`` and
    ``alternatives`` (see :func:`choose_by_confidence_delta`).
    """

    name: str
    label_source: str
    variant: str
    description: str
    alternatives: tuple[str, ...] = ()
    choice: str = "none"

    @property
    def end_to_end(self) -> bool:
        return self.label_source != "gt"

    @property
    def variants(self) -> tuple[str, ...]:
        return (self.variant, *self.alternatives)


MODES: dict[str, RoutingMode] = {m.name: m for m in (
    RoutingMode("gt_paper", "gt", "paper", "GT routing, paper CAPE (the paper's Table II protocol)"),
    RoutingMode("gt", "gt", "project", "GT routing, project CAPE (guided filter + gate on)"),
    RoutingMode("gt_no_guided", "gt", "no_guided", "GT routing, guided filter off, gate on"),
    RoutingMode("gt_no_gate", "gt", "no_gate", "GT routing, guided filter on, gate off"),
    RoutingMode("wem_paper", "wem", "paper", "WEM routing, paper CAPE (the paper's end-to-end path)"),
    RoutingMode("wem", "wem", "project", "WEM routing, project CAPE"),
    RoutingMode("experience", "experience", "project", "experience k-NN (leave-one-out) routing, project CAPE"),
    RoutingMode("experience_no_duplicates", "experience_no_duplicates", "project",
                "experience k-NN, near-duplicate scenes left out too, project CAPE"),
    RoutingMode("wem_experience", "wem_experience", "project",
                "WEM, k-NN label when WEM's top-2 spread < 0.15 (the quality node's rule), project CAPE"),
    RoutingMode("gt_tuned", "gt", "tuned", "GT routing, tuned CAPE"),
    RoutingMode("wem_tuned", "wem", "tuned", "WEM routing, tuned CAPE"),
    RoutingMode("experience_tuned", "experience", "tuned", "experience k-NN routing, tuned CAPE"),
    RoutingMode("wem_experience_tuned", "wem_experience", "tuned", "WEM + k-NN when ambiguous, tuned CAPE"),
    RoutingMode("experience_tuned_gate", "experience", "tuned",
                "experience k-NN routing, tuned CAPE, confidence gate (original frame unless the detector's "
                "confidence delta on the enhanced one is > 0)", choice="confidence_delta"),
    RoutingMode("experience_tuned_choice", "experience", "tuned",
                "experience k-NN routing, the tuned filter or the alternative, whichever has the larger "
                "confidence delta (> 0, else the original)", alternatives=("tuned_alternative",),
                choice="confidence_delta"),
)}
# the report leads with the first of these that ran
DEFAULT_HEADLINE = ("experience_tuned_choice", "experience_tuned", "experience", "wem_experience", "wem")
# end-to-end modes whose goals the report tabulates side by side (each gets its own EG-NMS floor)
GOAL_MODES = ("experience_tuned_choice", "experience_tuned_gate", "experience_tuned", "wem_experience_tuned")
