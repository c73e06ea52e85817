"""What a run leaves to look at: its ParaView collection, its collapse movie, and a stage's
contact sheet.

LIGGGHTS writes the VTK files itself (``dump custom/vtk`` for the spheres, ``dump mesh/vtm``
for the cylinder; see ``templates/repose.in.j2``), at the filled and the final state and, with
``vtk = "series"``, every ``frame_interval_s`` through lift and rest. ``write_pvd`` indexes
them in ``post/repose.pvd``: a run opens in ParaView as one time series, the spheres as part 0
and the cylinder as part 1, with an empty cylinder once it has been lifted off and removed.
The movie is made of side views of ``frames/frame_*.dump`` (the silhouettes the extractor
measures, on one fixed canvas), with the cylinder drawn where it is.
"""

from __future__ import annotations

import math
import shutil
import time
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from .dump import read_dump
from .store import atomic_write_text

PVD_NAME = "repose.pvd"
EMPTY_CYLINDER = "cylinder_removed.vtp"
MOVIE_WEBP = "collapse.webp"
MOVIE_MP4 = "collapse.mp4"
CONTACT_SHEET = "contact_sheet.png"

_EMPTY_POLYDATA = """<?xml version="1.0"?>
<VTKFile type="PolyData" version="0.1" byte_order="LittleEndian">
  <PolyData>
    <Piece NumberOfPoints="0" NumberOfVerts="0" NumberOfLines="0" NumberOfStrips="0" NumberOfPolys="0">
    </Piece>
  </PolyData>
</VTKFile>
"""


def _phase_steps(phases: dict[str, dict[str, Any]]) -> dict[str, int]:
    return {k: int(v["step"]) for k, v in phases.items() if str(v.get("step", "")).isdigit()}


def _state_step(steps: dict[str, int], tag: str) -> int | None:
    """The step of a state dump: the fill, or the final pile (where the rest criterion stopped,
    which is the run's end unless rest checkpoints follow it)."""
    if tag == "filled":
        return steps.get("filled")
    return steps.get("rest", steps.get("done"))


def _tagged(post: Path, prefix: str, suffix: str, steps: dict[str, int]) -> dict[int, Path]:
    """{step: file} of ``<prefix>_<step|filled|final><suffix>`` in ``post``; the states
    (filled, final) win over a series frame at the same step."""
    series, states = {}, {}
    for f in post.glob(f"{prefix}_*{suffix}"):
        tag = f.name[len(prefix) + 1:-len(suffix)]
        if tag.isdigit():
            series[int(tag)] = f
        elif tag in ("filled", "final") and (step := _state_step(steps, tag)) is not None:
            states[step] = f
    return {**series, **states}


def _vtm_piece(vtm: Path) -> str | None:
    """The file of the cylinder's block in a LIGGGHTS ``mesh/vtm`` file, relative to it."""
    try:
        return next((d.get("file") for d in ET.parse(vtm).iter("DataSet") if d.get("file")), None)
    except (ET.ParseError, OSError):
        return None


def write_pvd(run_dir: Path, timestep_s: float, phases: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Index a run's VTK files in ``post/repose.pvd``; what it holds (empty: no VTK files)."""
    post = Path(run_dir) / "post"
    steps = _phase_steps(phases)
    particles = _tagged(post, "particles", ".vtp", steps) if post.is_dir() else {}
    if not particles:
        return {}
    cylinder = {s: piece for s, f in _tagged(post, "cylinder", ".vtm", steps).items()
                if (piece := _vtm_piece(f)) is not None and (post / piece).is_file()}
    lifted = steps.get("lifted", math.inf)
    datasets = []
    for step in sorted(particles):
        t = f"{step * timestep_s:.9g}"
        datasets.append(f'    <DataSet timestep="{t}" part="0" file="{particles[step].name}"/>')
        if step in cylinder:
            datasets.append(f'    <DataSet timestep="{t}" part="1" file="{cylinder[step]}"/>')
        elif step >= lifted or not cylinder:  # lifted off and removed: an empty part 1
            datasets.append(f'    <DataSet timestep="{t}" part="1" file="{EMPTY_CYLINDER}"/>')
    atomic_write_text(post / EMPTY_CYLINDER, _EMPTY_POLYDATA)
    atomic_write_text(post / PVD_NAME, '<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n'
                      "  <Collection>\n" + "\n".join(datasets) + "\n  </Collection>\n</VTKFile>\n")
    return {"pvd": f"post/{PVD_NAME}", "vtk_frames": len(particles), "cylinder_frames": len(cylinder),
            "vtk_bytes": sum(f.stat().st_size for f in post.rglob("*") if f.is_file())}


def _canvas(first, last, cylinder_radius: float, cylinder_height: float) -> tuple[float, float]:
    """(half width, height) in metres of a movie frame: the pile at its widest (99 % of its
    spheres: a few straws spilled at the strike-off do not shrink the pile to a dot), half as
    high again as the fill (the cylinder leaves the frame at the top)."""
    def half(s):
        return float(np.quantile(np.hypot(s["x"], s["y"]) + s["radius"], 0.99)) if len(s) else 0.0
    top = float(np.max(first["z"] + first["radius"])) if len(first) else cylinder_height
    return 1.15 * max(half(first), half(last), cylinder_radius), 1.5 * min(top, cylinder_height)


def collapse_movie(run_dir: Path, ctx: dict[str, Any], phases: dict[str, dict[str, Any]],
                   width_px: int = 640) -> dict[str, Any]:
    """``collapse.webp`` (animated; plays in a browser) and ``collapse.mp4`` from the frames of
    a run; what was written (empty: no frames)."""
    import cv2

    from .render import silhouette

    run_dir = Path(run_dir)
    frames = sorted((int(f.stem.rsplit("_", 1)[1]), f) for f in (run_dir / "frames").glob("frame_*.dump")
                    if f.stem.rsplit("_", 1)[1].isdigit())
    if not frames:
        return {}
    snaps = [read_dump(f) for _, f in frames]
    steps = _phase_steps(phases)
    r_cyl, h_cyl = ctx["cylinder_radius"], ctx["cylinder_height"]
    half, top = _canvas(snaps[0], snaps[-1], r_cyl, h_cyl)
    mm_per_px = 2e3 * half / (width_px - 40)
    dt = ctx["timestep"]
    start, lifted = steps.get("filled", frames[0][0]), steps.get("lifted", math.inf)
    images = []
    for (step, _), snap in zip(frames, snaps, strict=True):
        img = cv2.cvtColor(silhouette(snap, 0.0, mm_per_px, frame_m=(half, top)), cv2.COLOR_GRAY2BGR)
        h, w = img.shape[:2]
        t = (step - start) * dt
        if step < lifted:  # the cylinder, lifted at its constant speed
            z0 = max(0.0, t) * ctx["lift_speed"]
            px = 1e3 / mm_per_px
            rows = (int(round(h - 20 - z0 * px)), int(round(h - 20 - (z0 + h_cyl) * px)))
            for side in (-1, 1):
                col = int(round(w / 2 + side * r_cyl * px))
                cv2.line(img, (col, rows[0]), (col, rows[1]), (160, 90, 30), 2)
        what = "lifting" if step < lifted else "at rest" if step == frames[-1][0] else "collapsing"
        cv2.putText(img, f"t = {t:5.2f} s  {what}", (10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 160), 1,
                    cv2.LINE_AA)
        images.append(img[: h - h % 2, : w - w % 2])  # even sizes for the video codec
    interval_s = (frames[1][0] - frames[0][0]) * dt if len(frames) > 1 else 0.04
    out: dict[str, Any] = {"movie_frames": len(images), "movie_interval_s": interval_s}
    anim = cv2.Animation()
    anim.frames = images
    anim.durations = [max(20, int(round(1e3 * interval_s)))] * len(images)
    if cv2.imwriteanimation(str(run_dir / MOVIE_WEBP), anim):
        out["movie"] = MOVIE_WEBP
    size = (images[0].shape[1], images[0].shape[0])
    writer = cv2.VideoWriter(str(run_dir / MOVIE_MP4), cv2.VideoWriter_fourcc(*"mp4v"),
                             min(60.0, max(1.0, 1.0 / interval_s)), size)
    if writer.isOpened():
        for img in images:
            writer.write(img)
        writer.release()
        out["movie_mp4"] = MOVIE_MP4
    if "movie" in out:  # the movie is what the frames were for (vtk = "series" keeps them as VTK)
        shutil.rmtree(run_dir / "frames", ignore_errors=True)
    return out


def run_media(run_dir: Path, ctx: dict[str, Any], phases: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The ParaView collection and the movie of a finished run, and what making them cost; a
    failure here is recorded (``error``), never a failed run."""
    started = time.perf_counter()
    out: dict[str, Any] = {}
    try:
        out.update(write_pvd(run_dir, ctx["timestep"], phases))
        if ctx.get("movie") == "yes":
            out.update(collapse_movie(run_dir, ctx, phases))
    except Exception as exc:  # noqa: BLE001 - pictures never fail a measured run
        out["error"] = f"{type(exc).__name__}: {exc}"
    if out:
        out["media_wall_s"] = round(time.perf_counter() - started, 3)
    return out


def contact_sheet(entries: list[dict[str, Any]], path: Path, title: str, *, columns: int = 6,
                  thumb_px: int = 200) -> Path | None:
    """One PNG with a thumbnail of every run's final pile (its first side view, fitted flanks
    drawn) and its angle or status; ``entries`` have ``label``, ``run_dir``, ``angle`` and
    ``status``, and ``partly_standing`` for a lump (its angle, marked, in orange). None when no
    run has rendered views."""
    import cv2

    from .profile import write_png

    entries = [e for e in entries if e.get("run_dir")]
    if not any((Path(e["run_dir"]) / "views").is_dir() for e in entries):
        return None  # no rendered piles (a Python backend, or --no-views)
    thumb_h, cap_h = int(thumb_px * 0.6), 34
    cols = min(columns, len(entries))
    rows = math.ceil(len(entries) / cols)
    sheet = np.full((40 + rows * (thumb_h + cap_h), cols * thumb_px, 3), 255, np.uint8)
    cv2.putText(sheet, title, (8, 26), cv2.FONT_HERSHEY_SIMPLEX, 0.65, (0, 0, 0), 1, cv2.LINE_AA)
    for i, e in enumerate(entries):
        y0, x0 = 40 + (i // cols) * (thumb_h + cap_h), (i % cols) * thumb_px
        views = sorted((Path(e["run_dir"]) / "views").glob("view_*.png"))
        img = cv2.imread(str(views[0])) if views else None
        cell = np.full((thumb_h, thumb_px, 3), 235, np.uint8)
        if img is not None:
            s = min((thumb_px - 6) / img.shape[1], (thumb_h - 6) / img.shape[0])
            small = cv2.resize(img, (max(1, int(img.shape[1] * s)), max(1, int(img.shape[0] * s))),
                               interpolation=cv2.INTER_AREA)
            oy, ox = (thumb_h - small.shape[0]) // 2, (thumb_px - small.shape[1]) // 2
            cell[oy:oy + small.shape[0], ox:ox + small.shape[1]] = small
        else:
            cv2.putText(cell, "no view", (10, thumb_h // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (90, 90, 90), 1)
        sheet[y0:y0 + thumb_h, x0:x0 + thumb_px] = cell
        angle = e.get("angle")
        ok = angle is not None and math.isfinite(angle)
        lump = ok and bool(e.get("partly_standing"))
        caption = (f"{e['label']}: {angle:.1f} deg, lump" if lump else f"{e['label']}: {angle:.1f} deg"
                   if ok else f"{e['label']}: {e.get('status', '?')}")
        cv2.putText(sheet, caption[:30], (x0 + 6, y0 + thumb_h + 22), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (0, 110, 220) if lump else (0, 0, 0) if ok else (0, 0, 190), 1, cv2.LINE_AA)
        cv2.rectangle(sheet, (x0, y0), (x0 + thumb_px - 1, y0 + thumb_h + cap_h - 1), (200, 200, 200), 1)
    write_png(path, sheet)
    return path
