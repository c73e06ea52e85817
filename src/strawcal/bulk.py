"""Bulk density of a simulated fill, measured as the paper measures the real straw.

Section 2.2.3 pours the straw freely into a container, strikes it level and divides the
straw's mass by the container's volume. The simulated fill is weighed the same way: the
straw mass inside the cylinder below the fill's level, over the volume of that cylinder.
The level, not the brim, bounds the volume even for a struck fill: the deck's strike-off
deletes every straw with a sphere above the brim, which leaves the surface a few mm below
it (174.8 of 180 mm at standard), where a straight edge would have left it level with
the brim; the level measures the packing itself.

The straw mass is the particle density times the *union* volume of the spheres there, found
on a voxel grid. That is exactly how LIGGGHTS weighs a multisphere body (its template mass
is the density times a Monte Carlo estimate of the union volume), so no body ids are needed,
and a straw cut by the strike-off plane or poking out of the top counts only for the part
inside the volume.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import MeasurementError

VOXELS_PER_RADIUS = 6  # union-volume error well below 1 % (tested against exact lenses)
BRIM_FRACTION = 0.95   # a fill whose level reaches 95 % of the strike height is full


@dataclass(frozen=True)
class BulkDensity:
    """The weighed fill: bulk density (kg/m3), solid fraction, and the volume it fills."""

    bulk_density_kg_m3: float
    solid_fraction: float
    fill_height_m: float
    cylinder_radius_m: float
    straw_mass_kg: float
    full_to_brim: bool

    def to_json(self) -> dict:
        return {"bulk_density_kg_m3": self.bulk_density_kg_m3, "solid_fraction": self.solid_fraction,
                "fill_height_m": self.fill_height_m, "straw_mass_kg": self.straw_mass_kg,
                "full_to_brim": self.full_to_brim}


def fill_level(x, y, z, radius, cylinder_radius_m: float) -> float:
    """The level of a struck or settled fill (m): the mean height of its upper envelope over
    the cylinder's cross-section, in square columns one sphere diameter wide."""
    x, y, z, radius = (np.asarray(a, float) for a in (x, y, z, radius))
    if len(z) == 0:
        return 0.0
    w = 2.0 * float(np.median(radius))
    n = int(math.ceil(cylinder_radius_m / w))
    centres = (np.arange(-n, n) + 0.5) * w
    cx, cy = np.meshgrid(centres, centres, indexing="ij")
    inside = np.hypot(cx, cy) <= cylinder_radius_m - 0.5 * w
    ix = np.clip(((x + n * w) / w).astype(int), 0, 2 * n - 1)
    iy = np.clip(((y + n * w) / w).astype(int), 0, 2 * n - 1)
    top = np.zeros((2 * n, 2 * n))
    np.maximum.at(top, (ix, iy), z + radius)
    return float(top[inside].mean())


def union_volume_inside(x, y, z, radius, cylinder_radius_m: float, height_m: float,
                        voxels_per_radius: int = VOXELS_PER_RADIUS) -> float:
    """Volume (m3) of the union of the spheres inside the cylinder r <= R, 0 <= z <= H.

    Each voxel of a grid of side r/``voxels_per_radius`` counts when its centre lies in some
    sphere and in the cylinder; sphere centres are not snapped to the grid.
    """
    x, y, z, radius = (np.asarray(a, float) for a in (x, y, z, radius))
    if len(x) == 0 or height_m <= 0:
        return 0.0
    h = float(np.min(radius)) / voxels_per_radius
    nxy = int(math.ceil(cylinder_radius_m / h))
    nz = int(math.ceil(height_m / h))
    occ = np.zeros((2 * nxy, 2 * nxy, nz), dtype=bool)
    keep = (np.hypot(x, y) - radius <= cylinder_radius_m) & (z - radius <= height_m) & (z + radius >= 0)
    x, y, z, radius = x[keep], y[keep], z[keep], radius[keep]
    for rad in np.unique(radius):
        m = int(math.ceil(rad / h)) + 1
        off = np.arange(-m, m + 1)
        ox, oy, oz = (a.ravel() for a in np.meshgrid(off, off, off, indexing="ij"))
        # only offsets whose voxel can reach the sphere from any centre within its base voxel
        near = np.sqrt((np.abs(ox) - 1).clip(0) ** 2 + (np.abs(oy) - 1).clip(0) ** 2
                       + (np.abs(oz) - 1).clip(0) ** 2) * h <= rad
        ox, oy, oz = ox[near], oy[near], oz[near]
        sel = radius == rad
        cx, cy, cz = x[sel], y[sel], z[sel]
        # voxel (i, j, k) has its centre at ((i - nxy + 0.5) h, (j - nxy + 0.5) h, (k + 0.5) h)
        bx, by, bz = (np.floor(c / h).astype(int) for c in (cx, cy, cz))
        for start in range(0, len(cx), 2048):
            s = slice(start, start + 2048)
            ix = bx[s, None] + ox[None, :]
            iy = by[s, None] + oy[None, :]
            iz = bz[s, None] + oz[None, :]
            px, py, pz = (ix + 0.5) * h, (iy + 0.5) * h, (iz + 0.5) * h
            hit = ((px - cx[s, None]) ** 2 + (py - cy[s, None]) ** 2 + (pz - cz[s, None]) ** 2
                   <= rad * rad)
            hit &= (px * px + py * py <= cylinder_radius_m ** 2) & (pz >= 0) & (pz <= height_m)
            occ[ix[hit] + nxy, iy[hit] + nxy, iz[hit]] = True
    return float(occ.sum()) * h ** 3


def bulk_density(x, y, z, radius, *, particle_density_kg_m3: float, cylinder_radius_m: float,
                 strike_height_m: float) -> BulkDensity:
    """Weigh a fill: straw mass inside the cylinder up to the fill's level, over that volume.

    ``full_to_brim`` says whether the level reaches 95 % of the strike height (a struck,
    full container) or the fill is partial; either is weighed up to its level.
    """
    level = fill_level(x, y, z, radius, cylinder_radius_m)
    if level <= 0:
        raise MeasurementError("the fill is empty: no straw to weigh (check fill_volume_fraction)")
    full = level >= BRIM_FRACTION * strike_height_m
    height = min(level, strike_height_m)
    solid = union_volume_inside(x, y, z, radius, cylinder_radius_m, height)
    volume = math.pi * cylinder_radius_m ** 2 * height
    fraction = solid / volume
    return BulkDensity(particle_density_kg_m3 * fraction, fraction, height, cylinder_radius_m,
                       particle_density_kg_m3 * solid, full)
