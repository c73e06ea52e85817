"""Side-view silhouettes of a simulated pile, measured with the photo extractor.

Each view is an orthographic projection of every sphere onto the vertical plane at one
azimuth (a filled disc per sphere, dark pile on a light background, like a backlit photo),
at a known scale. Views cover 0-180 degrees (the opposite side is the mirror image). The
same ``strawcal.profile.extract_profile`` that measures photos measures them.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from .config import DEFAULT_FLANK_BAND
from .dump import Snapshot
from .errors import MeasurementError
from .profile import draw_overlay, extract_profile, write_png


def silhouette(snapshot: Snapshot, azimuth_deg: float, mm_per_px: float,
               margin_px: int = 20, frame_m: tuple[float, float] | None = None) -> np.ndarray:
    """Gray image (uint8) of the pile seen along azimuth ``azimuth_deg``: pile 40, background 220.

    The image spans the pile, or ``frame_m`` = (half width, height) in metres when given (the
    frames of a movie); the plate is ``margin_px`` rows above the bottom, the axis centred.
    """
    x, y, z, r = (np.asarray(snapshot[k], float) for k in ("x", "y", "z", "radius"))
    a = math.radians(azimuth_deg)
    u = x * math.cos(a) + y * math.sin(a)
    scale = 1e3 / mm_per_px  # px per m
    if frame_m is not None:
        half, top = frame_m
    else:
        half = float(np.max(np.abs(u) + r)) if len(u) else 0.01
        top = float(np.max(z + r)) if len(z) else 0.01
    width = int(math.ceil(2 * half * scale)) + 2 * margin_px
    height = int(math.ceil(top * scale)) + 2 * margin_px
    img = np.full((height, width), 220, np.uint8)
    base_row = height - margin_px  # the plate z = 0
    cx = (u + half) * scale + margin_px
    cy = base_row - z * scale
    rad = np.maximum(1, np.round(r * scale)).astype(int)
    for px, py, pr in zip(np.round(cx).astype(int), np.round(cy).astype(int), rad, strict=True):
        cv2.circle(img, (int(px), int(py)), int(pr), 40, -1, lineType=cv2.LINE_8)
    img[base_row + 1:, :] = 220  # nothing below the plate
    return img


def measure_views(snapshot: Snapshot, out_dir: Path | None, *, n_views: int = 4,
                  mm_per_px: float | None = None, azimuth_offset_deg: float = 0.0,
                  band: tuple[float, float] = DEFAULT_FLANK_BAND) -> dict:
    """Render ``n_views`` silhouettes, measure both flanks of each; mean and spread of flanks.

    The views lie at ``azimuth_offset_deg + 180 i / n_views``; an offset of half a step
    (90 / n_views) gives a second, interleaved set of the same pile (the noise study).
    ``band`` is the height band of the flank fit (fractions of the pile height).
    """
    r_med = float(np.median(snapshot["radius"]))
    mm_per_px = mm_per_px or r_med * 1e3 / 8.0  # a sphere is 16 px across
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    views, flanks = [], []
    for i in range(n_views):
        az = azimuth_offset_deg + 180.0 * i / n_views
        img = silhouette(snapshot, az, mm_per_px)
        base = img.shape[0] - 21  # margin_px=20: the last pile row sits just above the plate
        entry = {"azimuth_deg": az}
        try:
            res = extract_profile(img, base_row=base, mm_per_px=mm_per_px, band=band)
            entry.update(left_deg=res.left_deg, right_deg=res.right_deg,
                         left_r2=res.left.r2, right_r2=res.right.r2)
            flanks += [res.left_deg, res.right_deg]
            if out_dir is not None:
                write_png(out_dir / f"view_{int(round(az)):03d}.png", draw_overlay(img, res))
        except MeasurementError as exc:
            entry["error"] = str(exc)
            if out_dir is not None:
                write_png(out_dir / f"view_{int(round(az)):03d}.png", img)
        views.append(entry)
    f = np.array(flanks)
    return {
        "angle_deg": float(f.mean()) if f.size else None,
        "sd_deg": float(f.std(ddof=1)) if f.size > 1 else (0.0 if f.size else None),
        "n_flanks": int(f.size), "mm_per_px": mm_per_px, "views": views,
        "method": "silhouette views, strawcal.profile.extract_profile "
                  f"(isodata, {100 * band[0]:g}-{100 * band[1]:g} % band)",
    }
