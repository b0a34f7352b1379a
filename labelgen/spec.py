"""LabelSpec: every constant and option of docs/labels.md, defaults = the spec (version 1)."""
from __future__ import annotations

from dataclasses import dataclass, field

from .errors import ConfigError

SPEC_VERSION = 1
CLASS_NAMES = ("volatile", "stable", "dynamic", "short_term")
IGNORE_CLASS = 255


@dataclass(frozen=True)
class LabelSpec:
    """Constants of the label spec. Frozen so a spec travels safely into workers and shards."""

    # section 3: depth stability
    eps: float = 0.2
    gamma: float = 3.0
    alpha_d: float = 2.0
    alpha_l: float = 1.0
    normalize: str = "minmax"          # minmax | log | none
    holes: str = "ignore"              # ignore | unstable
    percentile_low: float = 1.0
    percentile_high: float = 99.0
    flat_rel_tol: float = 1e-6         # p99 - p1 <= tol * p99 -> d_n = 0
    gauss_sigma: float = 1.0
    gauss_radius: int = 3
    min_support: float = 1e-3          # G * M below this -> D invalid
    # section 5: semantic weights per class 0..3 (volatile, stable, dynamic, short_term)
    class_weights: tuple[float, float, float, float] = (0.1, 1.0, 0.1, 0.5)
    unknown: str = "ignore"            # class for names found in no table: ignore|volatile|stable|dynamic|short_term
    version: int = field(default=SPEC_VERSION)

    def __post_init__(self):
        choices = {"normalize": ("minmax", "log", "none"), "holes": ("ignore", "unstable"),
                   "unknown": ("ignore",) + CLASS_NAMES}
        for key, allowed in choices.items():
            if getattr(self, key) not in allowed:
                raise ConfigError(f"spec.{key}={getattr(self, key)!r} is not one of {list(allowed)}")
        if len(self.class_weights) != 4:
            raise ConfigError(f"spec.class_weights needs 4 values (one per class), got {self.class_weights!r}")
        object.__setattr__(self, "class_weights", tuple(float(w) for w in self.class_weights))
        if not 0.0 <= self.eps < 1.0:
            raise ConfigError(f"spec.eps={self.eps} must be in [0, 1)")
        if self.gauss_radius < 1 or self.gauss_sigma <= 0:
            raise ConfigError("spec.gauss_radius must be >= 1 and spec.gauss_sigma > 0")
        if self.version != SPEC_VERSION:
            raise ConfigError(f"spec.version={self.version}: this labelgen implements spec version {SPEC_VERSION}")

    @property
    def unknown_class(self) -> int:
        """Class id given to names found in no taxonomy table."""
        return IGNORE_CLASS if self.unknown == "ignore" else CLASS_NAMES.index(self.unknown)
