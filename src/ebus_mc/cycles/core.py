"""The drive-cycle type shared by readers, the synthesizer and the model.

A ``Cycle`` is the commanded mission: the virtual driver's speed command
against time, the road grade against *position along the route* (a bus meets
a hill where it is, not when), an optional auxiliary-power trace against time,
and stop markers. Grade given against time in a file is mapped to position
along the commanded trajectory when read; the model then looks grade up at
the position the simulated bus has actually reached.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np


class CycleError(ValueError):
    """A cycle file or array is invalid (message names file, column, row and value)."""


@dataclasses.dataclass(frozen=True)
class Cycle:
    name: str
    time_s: np.ndarray            # (n,) strictly increasing, starts at 0
    speed_mps: np.ndarray         # (n,) speed command, >= 0
    grade_distance_m: np.ndarray  # (m,) strictly increasing positions along the route, starts at 0
    grade: np.ndarray             # (m,) road grade rise/run at those positions
    aux_power_w: np.ndarray | None = None  # (n,) auxiliary power on time_s, or None (use parameters)
    stop: np.ndarray | None = None         # (n,) bool, True where a planned stop (dwell) begins
    source: str = ""                        # file path, or how it was synthesized
    synthesized: bool = False
    meta: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])

    @property
    def distance_m(self) -> float:
        return float(np.trapezoid(self.speed_mps, self.time_s))

    def elevation_m(self) -> tuple[np.ndarray, np.ndarray]:
        """(distance_m, elevation_m) integrated from the grade profile, 0 at the start."""
        x, g = self.grade_distance_m, self.grade
        if x.size < 2:
            return x, np.zeros_like(x)
        rise = np.concatenate([[0.0], np.cumsum(0.5 * (g[1:] + g[:-1]) * np.diff(x))])
        return x, rise


def flat_grade() -> tuple[np.ndarray, np.ndarray]:
    return np.array([0.0, 1.0]), np.array([0.0, 0.0])


def grade_by_distance_from_time(time_s: np.ndarray, speed_mps: np.ndarray, grade_t: np.ndarray
                                ) -> tuple[np.ndarray, np.ndarray]:
    """Map grade sampled against time onto position along the commanded trajectory.

    Standstill samples (no distance gained) are merged into the sample that
    reached that position first.
    """
    dist = np.concatenate([[0.0], np.cumsum(0.5 * (speed_mps[1:] + speed_mps[:-1]) * np.diff(time_s))])
    keep = np.concatenate([[True], np.diff(dist) > 1e-9])
    x, g = dist[keep], np.asarray(grade_t, dtype=float)[keep]
    if x.size < 2:
        return flat_grade()
    return x, g
