"""The experience stream's weather estimate, whatever made it (k-NN votes or CLIP prompts)."""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Sequence

import numpy as np


@dataclass
class WeatherEstimate:
    """Probabilities over candidate conditions; ``condition`` is the most probable one."""

    conditions: tuple[str, ...]
    probabilities: np.ndarray          # float, same order as ``conditions``, sums to 1
    source: int
    neighbours: int = 0                # SED entries that voted (0 for CLIP)
    severity: float = math.nan         # NaN = unknown (the quality stream then keeps its own)
    extras: dict = field(default_factory=dict)

    @classmethod
    def from_scores(cls, conditions: Sequence[str], probabilities, source: int, **kwargs) -> "WeatherEstimate":
        probabilities = np.asarray(probabilities, np.float64)
        if len(conditions) != len(probabilities) or len(conditions) == 0:
            raise ValueError(f"{len(conditions)} conditions but {len(probabilities)} probabilities")
        total = probabilities.sum()
        if not np.isfinite(total) or total <= 0:
            raise ValueError(f"probabilities must be finite with a positive sum, got {probabilities}")
        return cls(tuple(conditions), probabilities / total, source, **kwargs)

    @property
    def index(self) -> int:
        return int(np.argmax(self.probabilities))

    @property
    def condition(self) -> str:
        return self.conditions[self.index]

    @property
    def confidence(self) -> float:
        return float(self.probabilities[self.index])

    @property
    def top2_spread(self) -> float:
        """p(first) - p(second), in [0, 1]; 1 when there is only one candidate."""
        if len(self.probabilities) < 2:
            return 1.0
        top = np.sort(self.probabilities)[::-1]
        return float(top[0] - top[1])

    def as_dict(self) -> dict:
        return dict(zip(self.conditions, (float(p) for p in self.probabilities)))
