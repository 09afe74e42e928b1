"""Plant parameters: the knobs of the sorting plant that are not part of a scenario."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

from envs.settings import SettingError

MATERIALS = ("A", "B", "C", "D")
"""The four materials of the input stream, in the order of every per-material array."""
CONTAINERS = ("A", "B", "C", "D", "E")
"""The five containers: one per material, and E for what is sorted out."""
N_MATERIALS = 4
OBS_SIZE = 33
"""Length of an observation vector (shared/SPEC-environment.md lays out its fields)."""
# Units of every material in the 25-unit batches the line starts with (spec, "State").
INITIAL_BATCH_UNITS = 25
INITIAL_ACCURACY = 0.8
MAX_BALE_SIZE = 1_000_000
"""Units in a bale at most: four sorters of at most 100 units a step fill no larger bale within
the longest horizon (10,000 steps), and the core's integers stay far from overflowing."""
MAX_PRESS_TIME = 10_000
"""Steps a press may be busy at most: the longest horizon; a longer press never outputs."""


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters of the plant (spec defaults)."""

    sorting_noise: float = 0.05
    """Relative accuracy noise n: each accuracy is multiplied by (1 + u), u uniform in [-n, 0)."""
    bale_size: int = 200
    """Units in one bale; a press starts when a container holds more than this."""
    press_time: int = 10
    """Steps a press is busy before it outputs its bales."""
    thresholds: tuple[float, float, float, float] = field(default=(0.85, 0.80, 0.75, 0.70))
    """Purity each container A-D must reach; the reward is the distance to it."""

    def __post_init__(self) -> None:
        noise = self.sorting_noise
        if not isinstance(noise, (int, float)) or not math.isfinite(noise) or not 0.0 <= noise < 1.0:
            raise SettingError("sorting_noise", f"must be a number in [0, 1), got {noise!r}")
        for name, maximum in (("bale_size", MAX_BALE_SIZE), ("press_time", MAX_PRESS_TIME)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise SettingError(name, f"must be a whole number of at least 1, got {value!r}")
            if value > maximum:
                raise SettingError(name, f"must be at most {maximum}, got {value}")
        thresholds = tuple(self.thresholds)
        if len(thresholds) != N_MATERIALS or not all(
            isinstance(x, (int, float)) and 0.0 < x <= 1.0 for x in thresholds
        ):
            raise SettingError(
                "thresholds", f"must be four purities in (0, 1] for containers A-D, got {self.thresholds!r}"
            )
        object.__setattr__(self, "sorting_noise", float(noise))
        object.__setattr__(self, "thresholds", tuple(float(x) for x in thresholds))

    def to_dict(self) -> dict:
        data = asdict(self)
        data["thresholds"] = list(self.thresholds)
        return data


def make_params(params: PlantParams | None = None, **overrides) -> PlantParams:
    """Return `params` (or the defaults) with keyword overrides applied, rejecting unknown names."""
    base = params if params is not None else PlantParams()
    unknown = set(overrides) - set(PlantParams.__dataclass_fields__)
    if unknown:
        known = ", ".join(PlantParams.__dataclass_fields__)
        raise TypeError(f"unknown plant parameter(s) {sorted(unknown)}; known: {known}")
    if not overrides:
        return base
    merged = base.to_dict() | overrides
    merged["thresholds"] = tuple(merged["thresholds"])
    return PlantParams(**merged)
