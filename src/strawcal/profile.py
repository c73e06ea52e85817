"""Repose-angle extraction from a side image of a pile (photo or rendered silhouette).

The paper's workflow (section 2.2.6): grayscale, iterative threshold, boundary, fill,
line fit of the boundary. Here: grayscale -> threshold (isodata, the iterative
intermeans method, or Otsu) -> automatic polarity -> largest connected component touching
the base, holes filled, specks removed -> outer boundary per row -> robust line fit of each
flank over a height band (default 20-80 % of the pile height) -> angles.

Pure functions: arrays in, a frozen dataclass out; no file I/O (see ``read_image``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .config import DEFAULT_FLANK_BAND
from .errors import InputError, MeasurementError
from .store import atomic_write_bytes


@dataclass(frozen=True)
class FlankFit:
    """A straight-line fit x = a + b * y of one flank (pixels; y down the image)."""

    angle_deg: float
    r2: float
    rmse_px: float
    intercept: float
    slope: float
    n_points: int


@dataclass(frozen=True)
class ProfileResult:
    """The measured pile: flank angles, fit quality, size, and what the extractor decided."""

    angle_deg: float
    left_deg: float
    right_deg: float
    left: FlankFit
    right: FlankFit
    height_px: int
    base_width_px: int
    base_row: int
    top_row: int
    threshold: float
    polarity: str
    band: tuple[float, float]
    mm_per_px: float | None = None
    height_mm: float | None = None
    base_width_mm: float | None = None
    mask: np.ndarray | None = field(default=None, repr=False, compare=False)
    roi: tuple[int, int, int, int] | None = None

    def summary(self) -> dict:
        """JSON-ready numbers (no mask)."""
        out = {k: getattr(self, k) for k in ("angle_deg", "left_deg", "right_deg", "height_px",
                                             "base_width_px", "base_row", "top_row", "threshold",
                                             "polarity", "mm_per_px", "height_mm", "base_width_mm")}
        out["band"] = list(self.band)
        out["roi"] = list(self.roi) if self.roi else None
        for side in ("left", "right"):
            fit: FlankFit = getattr(self, side)
            out[f"{side}_r2"] = fit.r2
            out[f"{side}_rmse_px"] = fit.rmse_px
            out[f"{side}_n_points"] = fit.n_points
        return out


def read_image(path: str | Path) -> np.ndarray:
    """Read an image file as an array (raises InputError for unreadable files)."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"image {str(p)!r} does not exist")
    data = np.fromfile(str(p), dtype=np.uint8)
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if img is None:
        raise InputError(f"{str(p)!r} is not a readable image (PNG, JPEG, TIFF, BMP, PPM ...)")
    return img


def to_gray(img: np.ndarray) -> np.ndarray:
    """8-bit grayscale of a gray, BGR or BGRA image (16-bit is scaled down)."""
    if img.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        img = cv2.cvtColor(img, code)
    if img.dtype != np.uint8:
        img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return img


def isodata_threshold(gray: np.ndarray, tol: float = 0.5) -> float:
    """Ridler-Calvard iterative intermeans threshold on the histogram (the paper's method).

    Hand-written (a few lines on a 256-bin histogram) because scikit-image is not a
    dependency; ``otsu`` is the OpenCV alternative.
    """
    hist = cv2.calcHist([np.ascontiguousarray(gray)], [0], None, [256], [0, 256]).ravel().astype(float)
    levels = np.arange(256, dtype=float)
    t = float((hist * levels).sum() / hist.sum())
    for _ in range(256):
        lo, hi = levels <= t, levels > t
        if hist[lo].sum() == 0 or hist[hi].sum() == 0:
            break
        m_lo = (hist[lo] * levels[lo]).sum() / hist[lo].sum()
        m_hi = (hist[hi] * levels[hi]).sum() / hist[hi].sum()
        new = 0.5 * (m_lo + m_hi)
        if abs(new - t) < tol:
            t = new
            break
        t = new
    return t


def _fit_flank(xs: np.ndarray, ys: np.ndarray, side: str) -> FlankFit:
    """Least squares x = a + b y, then one pass without residuals beyond 3 MAD."""
    keep = np.ones(len(xs), bool)
    for _ in range(2):
        b, a = np.polyfit(ys[keep], xs[keep], 1)
        res = xs - (a + b * ys)
        mad = np.median(np.abs(res[keep] - np.median(res[keep]))) * 1.4826
        if mad <= 0:
            break
        keep = np.abs(res) <= 3.0 * max(mad, 0.5)
        if keep.sum() < 3:
            keep[:] = True
            break
    b, a = np.polyfit(ys[keep], xs[keep], 1)
    pred = a + b * ys[keep]
    ss_res = float(((xs[keep] - pred) ** 2).sum())
    ss_tot = float(((xs[keep] - xs[keep].mean()) ** 2).sum())
    # y grows downwards: the left flank moves left (x falls) as y grows towards the base
    if (side == "left" and b >= 0) or (side == "right" and b <= 0):
        angle = 90.0 if abs(b) < 1e-12 else float("nan")
    else:
        angle = math.degrees(math.atan(1.0 / abs(b)))
    return FlankFit(angle, 1.0 - ss_res / ss_tot if ss_tot > 0 else 1.0,
                    math.sqrt(ss_res / keep.sum()), float(a), float(b), int(keep.sum()))


def extract_profile(img: np.ndarray, *, roi: tuple[int, int, int, int] | None = None,
                    method: str = "isodata", polarity: str = "auto",
                    band: tuple[float, float] = DEFAULT_FLANK_BAND, base_row: int | None = None,
                    mm_per_px: float | None = None, reference_mm: float | None = None,
                    min_speck_px: int | None = None) -> ProfileResult:
    """Measure the repose angle of the pile in ``img`` (see the module docstring).

    ``roi`` is (x, y, w, h) in pixels; ``base_row`` (within the ROI) overrides the detected
    base; ``reference_mm`` is the real width of the ROI (or image) and sets the scale.
    """
    if method not in ("isodata", "otsu"):
        raise InputError(f"threshold method {method!r} unknown; use 'isodata' or 'otsu'")
    if polarity not in ("auto", "dark", "light"):
        raise InputError(f"polarity {polarity!r} unknown; use 'auto', 'dark' or 'light'")
    if not (0.0 <= band[0] < band[1] <= 1.0):
        raise InputError(f"height band {band} must satisfy 0 <= low < high <= 1")
    for option, value in (("--reference-mm", reference_mm), ("--mm-per-px", mm_per_px)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise InputError(f"{option} {value} must be a positive finite number")
    gray = to_gray(np.asarray(img))
    if roi is not None:
        x, y, w, h = roi
        if w <= 0 or h <= 0 or x < 0 or y < 0 or x + w > gray.shape[1] or y + h > gray.shape[0]:
            raise InputError(f"--roi {x},{y},{w},{h} does not lie inside the "
                             f"{gray.shape[1]}x{gray.shape[0]} image")
        gray = gray[y:y + h, x:x + w]
    if gray.shape[0] < 16 or gray.shape[1] < 16:
        raise MeasurementError(f"image region {gray.shape[1]}x{gray.shape[0]} px is too small: the "
                               "profile extractor needs at least 16x16 px; use a larger image or --roi")
    if int(gray.max()) - int(gray.min()) < 10:
        raise MeasurementError("the image is (nearly) uniform: there is no pile to measure")
    if reference_mm is not None:
        mm_per_px = reference_mm / gray.shape[1]

    blur = cv2.GaussianBlur(gray, (5, 5), 0)
    if method == "otsu":
        t, _ = cv2.threshold(blur, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    else:
        t = isodata_threshold(blur)
    above = (blur > t).astype(np.uint8)
    if polarity == "auto":
        # The background holds the top rows and the upper halves of the side columns.
        hh = gray.shape[0]
        border = np.concatenate([above[0], above[: hh // 2, 0], above[: hh // 2, -1]])
        polarity = "dark" if border.mean() > 0.5 else "light"
    mask = (1 - above) if polarity == "dark" else above

    if base_row is None:
        # a base plate seen in the image is a (nearly) full-width foreground band at the bottom
        full = mask.mean(axis=1) > 0.9
        r_ = mask.shape[0] - 1
        while r_ > 0 and full[r_]:
            r_ -= 1
        if r_ < mask.shape[0] - 1:
            base_row = r_
    if base_row is not None:
        if not 0 < base_row < mask.shape[0]:
            raise InputError(f"--base-row {base_row} is outside the image region (0-{mask.shape[0] - 1})")
        mask = mask.copy()
        mask[base_row + 1:] = 0
    speck = min_speck_px if min_speck_px is not None else max(9, gray.size // 20000)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
    # External contours: tracing outlines is much cheaper than labelling every pixel, and
    # filling the chosen outline fills its holes (imfill) in the same step.
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        raise MeasurementError("no pile found: thresholding left no foreground")
    boxes = np.array([cv2.boundingRect(c) for c in contours])
    bottoms = boxes[:, 1] + boxes[:, 3] - 1
    areas = np.array([cv2.contourArea(c) + len(c) for c in contours])
    lowest = bottoms.max() if base_row is None else base_row
    touching = np.where((bottoms >= lowest - max(2, gray.shape[0] // 100)) & (areas >= speck))[0]
    if touching.size == 0:
        raise MeasurementError("no pile found touching the base line")
    best = int(touching[np.argmax(areas[touching])])
    pile = np.zeros_like(mask)
    cv2.drawContours(pile, contours, best, 1, thickness=cv2.FILLED)
    if base_row is not None:
        pile[base_row + 1:] = 0
    if areas[best] < 50:
        raise MeasurementError("no pile found: the largest object touching the base is a speck")

    bx, by, bw, bh = (int(v) for v in boxes[best])
    top_row = by
    base = by + bh - 1 if base_row is None else int(base_row)
    if top_row == 0:
        raise MeasurementError("the pile is cut by the top image border; widen the image or ROI")
    cols_at_base = np.where(pile[base])[0] if base < pile.shape[0] else np.array([])
    if bx == 0 or bx + bw >= pile.shape[1]:
        raise MeasurementError("the pile is cut by the left or right image border; widen the ROI")
    height = base - top_row
    if height < 10:
        raise MeasurementError(f"the pile is only {height} px high; use a larger image or ROI")

    sub = pile[top_row:base + 1, bx:bx + bw].astype(bool)
    has = sub.any(axis=1)
    ys = np.arange(top_row, base + 1, dtype=float)[has]
    lefts = bx + np.argmax(sub, axis=1)[has].astype(float)
    # outer pixel edge on the right, symmetric with the left one
    rights = bx + (sub.shape[1] - np.argmax(sub[:, ::-1], axis=1))[has].astype(float)
    hgt = base - ys
    sel = (hgt >= band[0] * height) & (hgt <= band[1] * height)
    if sel.sum() < 3:
        raise MeasurementError("too few boundary rows inside the height band to fit the flanks")
    left = _fit_flank(lefts[sel], ys[sel], "left")
    right = _fit_flank(rights[sel], ys[sel], "right")
    if not (math.isfinite(left.angle_deg) and math.isfinite(right.angle_deg)):
        raise MeasurementError("a flank leans the wrong way: this is not a heap on a base plate")
    width = int(cols_at_base[-1] - cols_at_base[0] + 1) if cols_at_base.size else 0
    return ProfileResult(
        angle_deg=0.5 * (left.angle_deg + right.angle_deg), left_deg=left.angle_deg,
        right_deg=right.angle_deg, left=left, right=right, height_px=int(height),
        base_width_px=width, base_row=base, top_row=top_row, threshold=float(t),
        polarity=polarity, band=tuple(band), mm_per_px=mm_per_px,
        height_mm=height * mm_per_px if mm_per_px else None,
        base_width_mm=width * mm_per_px if mm_per_px else None, mask=pile, roi=roi)


def draw_overlay(img: np.ndarray, res: ProfileResult) -> np.ndarray:
    """A BGR picture: the image, the pile mask tinted, its boundary, the fitted lines, angles."""
    gray = to_gray(np.asarray(img))
    out = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    ox, oy = (res.roi[0], res.roi[1]) if res.roi else (0, 0)
    if res.mask is not None:
        h, w = res.mask.shape
        view = out[oy:oy + h, ox:ox + w]
        tint = view.copy()
        tint[res.mask > 0] = (0.5 * tint[res.mask > 0] + np.array([90, 60, 0])).clip(0, 255)
        view[:] = tint
        contours, _ = cv2.findContours(res.mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(view, contours, -1, (0, 200, 0), 1)
    thick = max(1, out.shape[0] // 400)
    h = res.base_row - res.top_row
    for fit, name in ((res.left, "L"), (res.right, "R")):
        y0 = res.base_row - res.band[0] * h
        y1 = res.base_row - res.band[1] * h
        p0 = (int(ox + fit.intercept + fit.slope * y0), int(oy + y0))
        p1 = (int(ox + fit.intercept + fit.slope * y1), int(oy + y1))
        cv2.line(out, p0, p1, (0, 0, 255), thick + 1)
        cv2.putText(out, f"{name} {fit.angle_deg:.1f} deg", (p1[0] - 40 if name == "L" else p1[0] + 5,
                    max(15, p1[1] - 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.4 * (thick + 1), (0, 0, 255), thick)
    cv2.line(out, (ox, oy + res.base_row), (ox + (res.mask.shape[1] if res.mask is not None else out.shape[1]),
             oy + res.base_row), (255, 0, 0), thick)
    cv2.putText(out, f"angle {res.angle_deg:.2f} deg", (ox + 10, oy + 25), cv2.FONT_HERSHEY_SIMPLEX,
                0.6 * (thick + 1) / 1.5, (0, 0, 255), thick)
    return out


def write_png(path: str | Path, img: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", img)
    if not ok:  # pragma: no cover
        raise InputError(f"could not encode {path}")
    p = Path(path)
    if not p.parent.is_dir():
        raise InputError(f"cannot write {str(p)!r}: the folder {str(p.parent)!r} does not exist")
    try:
        atomic_write_bytes(p, buf.tobytes())
    except OSError as exc:
        raise InputError(f"cannot write {str(p)!r}: {exc.strerror}") from None
