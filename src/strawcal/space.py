"""Factors and the one place that scales coded design levels to natural units.

Designs are built in coded units (-1 .. +1, +-alpha); ``ParameterSpace.to_natural`` and
``to_coded`` are the only conversions. Coded -1 is a factor's ``low``, +1 its ``high``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from .errors import ConfigError


def _round_sig(x: np.ndarray, digits: int) -> np.ndarray:
    x = np.asarray(x, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        mag = np.where(x != 0, np.floor(np.log10(np.abs(x))), 0)
    scale = 10.0 ** (digits - 1 - mag)
    return np.round(x * scale) / scale


@dataclass(frozen=True)
class Factor:
    """One contact parameter: Table 5 code, readable name, unit, design range, default."""

    code: str
    name: str
    unit: str
    low: float
    high: float
    default: float

    def __post_init__(self):
        if not self.low < self.high:
            raise ConfigError(f"parameters.{self.name}: `low < high` must hold, but got "
                              f"(low={self.low}, high={self.high}). Swap or correct them.")

    @property
    def center(self) -> float:
        return 0.5 * (self.low + self.high)

    @property
    def half_range(self) -> float:
        return 0.5 * (self.high - self.low)


@dataclass(frozen=True)
class ParameterSpace:
    """An ordered set of factors (plain data, SALib-style)."""

    factors: tuple[Factor, ...]

    # name -> (code, unit, physically admissible (lo, hi)); the design range must lie inside.
    # LIGGGHTS refuses a restitution of 0.05 or less ("0.05 < coefficientRestitution <= 1
    # required", global_properties.cpp), so those lows are excluded (LOW_EXCLUDED).
    KNOWN = {
        "restitution_straw_straw": ("A", "", (0.05, 1.0)),
        "static_friction_straw_straw": ("B", "", (0.0, 5.0)),
        "rolling_friction_straw_straw": ("C", "", (0.0, 5.0)),
        "restitution_straw_steel": ("D", "", (0.05, 1.0)),
        "static_friction_straw_steel": ("E", "", (0.0, 5.0)),
        "rolling_friction_straw_steel": ("F", "", (0.0, 5.0)),
        "jkr_surface_energy": ("G", "J/m2", (0.0, 10.0)),
    }
    LOW_EXCLUDED = frozenset({"restitution_straw_straw", "restitution_straw_steel"})

    @classmethod
    def code_of_key(cls) -> dict[str, str]:
        """Every known factor name and code -> its code (``"jkr_surface_energy"`` and ``"G"``
        -> ``"G"``): the keys a config, a ``--set`` or a table column may name a factor by."""
        return {**{n: c for n, (c, _, _) in cls.KNOWN.items()},
                **{c: c for c, _, _ in cls.KNOWN.values()}}

    @classmethod
    def known_name(cls, key: str) -> str | None:
        """The factor name of a code or name (``"G"`` -> ``"jkr_surface_energy"``), else None."""
        if key in cls.KNOWN:
            return key
        return next((n for n, (c, _, _) in cls.KNOWN.items() if c == key), None)

    @classmethod
    def admissible(cls, name: str) -> tuple[float, float, bool]:
        """A factor's physically admissible ``(lo, hi, lo_excluded)``."""
        lo, hi = cls.KNOWN[name][2]
        return lo, hi, name in cls.LOW_EXCLUDED

    @classmethod
    def admissible_text(cls, name: str) -> str:
        """``[0.0, 5.0]`` or ``(0.05, 1.0]``, with the unit."""
        lo, hi, excluded = cls.admissible(name)
        unit = cls.KNOWN[name][1]
        return f"{'(' if excluded else '['}{lo}, {hi}]{' ' + unit if unit else ''}"

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.factors]

    @property
    def codes(self) -> list[str]:
        return [f.code for f in self.factors]

    def __len__(self) -> int:
        return len(self.factors)

    def factor(self, key: str) -> Factor:
        """Look a factor up by code (``"C"``) or name (``"rolling_friction_straw_straw"``)."""
        for f in self.factors:
            if key in (f.code, f.name):
                return f
        raise ConfigError(f"unknown parameter {key!r}; known: "
                          + ", ".join(f"{f.code}={f.name}" for f in self.factors))

    def subset(self, keys: Sequence[str]) -> ParameterSpace:
        """The factors named by ``keys`` (codes or names), in that order."""
        return ParameterSpace(tuple(self.factor(k) for k in keys))

    def with_range(self, key: str, low: float, high: float) -> ParameterSpace:
        """A copy in which one factor has a new design range (default kept if inside)."""
        f = self.factor(key)
        default = min(max(f.default, low), high)
        new = replace(f, low=float(low), high=float(high), default=default)
        return ParameterSpace(tuple(new if g.code == f.code else g for g in self.factors))

    def defaults(self) -> dict[str, float]:
        return {f.name: f.default for f in self.factors}

    def to_natural(self, coded: np.ndarray) -> np.ndarray:
        """Coded levels (n x k, -1 = low, +1 = high) to natural units."""
        coded = np.atleast_2d(np.asarray(coded, dtype=float))
        if coded.shape[1] != len(self):
            raise ConfigError(f"a coded design with {coded.shape[1]} columns does not fit "
                              f"{len(self)} factors ({', '.join(self.codes)}).")
        centers = np.array([f.center for f in self.factors])
        halves = np.array([f.half_range for f in self.factors])
        # 12 significant digits: the same level reached by different arithmetic (a narrowed
        # range, say) must give the same run id
        return _round_sig(centers + coded * halves, 12)

    def to_coded(self, natural: np.ndarray) -> np.ndarray:
        """Natural units (n x k) to coded levels."""
        natural = np.atleast_2d(np.asarray(natural, dtype=float))
        centers = np.array([f.center for f in self.factors])
        halves = np.array([f.half_range for f in self.factors])
        return (natural - centers) / halves

    def validate_point(self, values: Mapping[str, float], *, allow_outside: bool = True) -> None:
        """Check that values are finite numbers inside the admissible physical range."""
        for name, v in values.items():
            f = self.factor(name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ConfigError(f"{f.name} = {v!r} is not a finite number; give a plain number.")
            lo, hi, lo_excluded = self.admissible(f.name)
            if not (lo < v if lo_excluded else lo <= v) or not v <= hi:
                raise ConfigError(f"{f.name} = {v!r} is outside the admissible range "
                                  f"{self.admissible_text(f.name)}. Use a value inside it.")
            if not allow_outside and not f.low <= v <= f.high:
                raise ConfigError(f"{f.name} = {v!r} is outside its design range "
                                  f"[{f.low}, {f.high}]. Widen the range in the config.")
