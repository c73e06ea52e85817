"""Repose angle from final particle positions: radial surface profiles per azimuthal sector.

For each of ``n_sectors`` sectors around the cylinder axis the upper envelope of the pile
(max of z + r per radial bin, bins one sphere diameter wide) is fitted by a straight line
over a height band of the pile (default 20-80 % of the sector's height, so the rounded top
and the toe do not bias it). The angle is the mean over sectors; its spread is their sd.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ProfileAngle:
    """Geometric repose angle from positions (degrees; lengths in m)."""

    angle_deg: float
    sd_deg: float
    sector_angles_deg: tuple[float, ...]
    n_valid_sectors: int
    pile_height_m: float
    base_radius_m: float


@dataclass(frozen=True)
class PileShape:
    """Summary numbers used to tell a collapsed pile from a standing column."""

    height_m: float
    footprint_radius_m: float


def pile_shape(x, y, z, radius, center=(0.0, 0.0)) -> PileShape:
    top = np.asarray(z) + np.asarray(radius)
    rr = np.hypot(np.asarray(x) - center[0], np.asarray(y) - center[1])
    if len(top) == 0:
        return PileShape(0.0, 0.0)
    return PileShape(float(np.percentile(top, 99)), float(np.percentile(rr, 95)))


def profile_angle(x, y, z, radius, *, n_sectors: int = 8, band: tuple[float, float] = (0.2, 0.8),
                  center=(0.0, 0.0)) -> ProfileAngle:
    """Fit the flank of each azimuthal sector; NaN angle when no sector can be fitted."""
    x, y, z, radius = (np.asarray(a, dtype=float) for a in (x, y, z, radius))
    top = z + radius
    rr = np.hypot(x - center[0], y - center[1])
    phi = np.mod(np.arctan2(y - center[1], x - center[0]), 2 * math.pi)
    width = 2.0 * float(np.median(radius)) if len(radius) else 1.0
    sector = np.minimum((phi / (2 * math.pi) * n_sectors).astype(int), n_sectors - 1)
    rbin = (rr / width).astype(int)
    angles = []
    for s in range(n_sectors):
        sel = sector == s
        if sel.sum() < 5:
            continue
        nb = int(rbin[sel].max()) + 1
        env = np.full(nb, np.nan)
        np.fmax.at(env, rbin[sel], top[sel])
        h = float(np.nanmax(env))
        peak = int(np.nanargmax(env))
        rc = (np.arange(nb) + 0.5) * width
        keep = (np.arange(nb) >= peak) & np.isfinite(env) & (env >= band[0] * h) & (env <= band[1] * h)
        if keep.sum() < 3:
            continue
        slope = np.polyfit(rc[keep], env[keep], 1)[0]
        angles.append(math.degrees(math.atan(max(-slope, 0.0))))
    shape = pile_shape(x, y, z, radius, center)
    if not angles:
        return ProfileAngle(math.nan, math.nan, (), 0, shape.height_m, shape.footprint_radius_m)
    a = np.array(angles)
    return ProfileAngle(float(a.mean()), float(a.std(ddof=1)) if len(a) > 1 else 0.0,
                        tuple(float(v) for v in a), len(a), shape.height_m, shape.footprint_radius_m)


@dataclass(frozen=True)
class ConeAngle:
    """A cone fitted to the whole upper surface of the pile (all azimuths at once)."""

    angle_deg: float
    r2: float
    n_rings: int
    apex_height_m: float


def cone_angle(x, y, z, radius, *, band: tuple[float, float] = (0.2, 0.8),
               center=(0.0, 0.0)) -> ConeAngle:
    """Slope of the pile's heightmap: the upper envelope in square columns one sphere
    diameter wide, its median per ring of one diameter around the axis, and a line through
    the rings whose median height lies in ``band`` of the highest ring's (outside the peak).

    Unlike a silhouette, which sees only the outermost straw at each height, this averages
    the surface over every azimuth.
    """
    x, y, z, radius = (np.asarray(a, dtype=float) for a in (x, y, z, radius))
    if len(x) < 10:
        return ConeAngle(math.nan, math.nan, 0, math.nan)
    w = 2.0 * float(np.median(radius))
    ix = np.floor((x - center[0]) / w).astype(int)
    iy = np.floor((y - center[1]) / w).astype(int)
    cells: dict[tuple[int, int], float] = {}
    for i, j, t in zip(ix, iy, z + radius, strict=True):
        key = (int(i), int(j))
        if t > cells.get(key, -math.inf):
            cells[key] = float(t)
    keys = np.array(list(cells))
    tops = np.array(list(cells.values()))
    rho = np.hypot((keys[:, 0] + 0.5) * w, (keys[:, 1] + 0.5) * w)
    ring = (rho / w).astype(int)
    rings = np.unique(ring)
    med = np.array([np.median(tops[ring == k]) for k in rings])
    rc = (rings + 0.5) * w
    h = float(med.max())
    peak = int(np.argmax(med))
    keep = (np.arange(len(rings)) >= peak) & (med >= band[0] * h) & (med <= band[1] * h)
    if keep.sum() < 3:
        return ConeAngle(math.nan, math.nan, int(keep.sum()), h)
    slope, icpt = np.polyfit(rc[keep], med[keep], 1)
    pred = icpt + slope * rc[keep]
    ss = float(((med[keep] - med[keep].mean()) ** 2).sum())
    r2 = 1.0 - float(((med[keep] - pred) ** 2).sum()) / ss if ss > 0 else math.nan
    return ConeAngle(math.degrees(math.atan(max(-slope, 0.0))), r2, int(keep.sum()), h)


STANDING_HEIGHT_RATIO = 0.8
STANDING_WALL_DEG = 70.0


def wall_flanks(image: dict | None, limit_deg: float = STANDING_WALL_DEG) -> tuple[int, int]:
    """(flanks steeper than ``limit_deg``, views whose flank leans the wrong way) in a run's
    image measurement (result.json ``image``): the marks of a pile that partly stands, a
    cohesive block with a wall on one side and a slope on the other.

    >>> wall_flanks({"views": [{"left_deg": 15.7, "right_deg": 89.8},
    ...                        {"error": "a flank leans the wrong way: this is not a heap on a base plate"}]})
    (1, 1)
    """
    views = (image or {}).get("views") or []
    steep = sum(1 for v in views for side in ("left_deg", "right_deg") if (v.get(side) or 0.0) > limit_deg)
    wrong = sum(1 for v in views if "leans the wrong way" in (v.get("error") or ""))
    return steep, wrong


def no_angle_status(image: dict) -> tuple[str, str]:
    """(status, reason) of a run whose rendered views gave no image angle: "standing" when at
    least half the views show a flank leaning the wrong way (a lump that overhangs its base,
    not a heap), else "failed" with the views' errors. Never the profile angle instead: the
    two estimators read about 14 degrees apart, and a mean must not mix them.

    >>> no_angle_status({"views": [{"error": "a flank leans the wrong way: this is not a heap on a base plate"}] * 8})
    ('standing', 'no heap: 8 of 8 views show a flank leaning the wrong way (the pile overhangs its base); no angle')
    """
    views = image.get("views") or []
    wrong = wall_flanks(image)[1]
    if views and 2 * wrong >= len(views):
        return "standing", (f"no heap: {wrong} of {len(views)} views show a flank leaning the wrong way "
                            "(the pile overhangs its base); no angle")
    errors = sorted({v["error"] for v in views if v.get("error")})
    return "failed", "no flank could be fitted in any view" + (": " + "; ".join(errors) if errors else "")


def is_standing(final: PileShape, filled: PileShape, cylinder_radius_m: float,
                wall_angle_deg: float | None = None) -> bool:
    """The column did not collapse: it kept most of its height, and either its footprint
    or its near-vertical walls (mean silhouette flank above 70 degrees)."""
    if final.height_m <= STANDING_HEIGHT_RATIO * filled.height_m:
        return False
    return (final.footprint_radius_m < 1.25 * cylinder_radius_m
            or (wall_angle_deg is not None and wall_angle_deg > STANDING_WALL_DEG))
