"""How soon after the lift a pile's image angle is set: the question behind the rest criterion.

A standard run spends about a third of its wall time resting after the lift (the script prints
the share for the runs it reads, from their logs' time stamps), until the rms velocity
falls below ``rest_vrms_m_s`` after at least ``rest_min_s``. If the angle stops moving long
before that, a shorter rest would make every standard run cheaper. This script measures it
on runs stored with ParaView frames through lift and rest (``--set
fidelity.NAME.vtk='"series"'``, an output option outside the run id): for every frame after
the lift it renders the run's views and measures the image angle as the run measured its
``final.dump``, and prints, per time after the lift (frames binned by the frame interval),
the heaps' mean difference from their final angle with its 95 % CI (paired, n heaps), how far
the rest went, each heap's time from which its angle stays within ``--within`` degrees of its
final angle (and the share of its rest after that), and the earliest time from which every
later bin's 95 % CI lies within ``--within`` degrees of the final angle. Partly standing lumps are left out as everywhere.
Usage (the vtk package reads the frames: pip install vtk):

    python benchmarks/rest_time.py FOLDER [FOLDER ...] [--within 1] [--plot rest_time.png]
"""

import argparse
import json
import math
import statistics
import sys
from pathlib import Path

import numpy as np
from scipy import stats

from strawcal.config import DEFAULT_FLANK_BAND
from strawcal.dump import Snapshot, read_dump
from strawcal.render import measure_views
from strawcal.runner import LOG_NAME, phase_wall_times
from strawcal.verdict import partly_standing


def read_vtp(path: Path) -> Snapshot:
    """A ParaView particle frame (``dump custom/vtk``) as a Snapshot of x, y, z and radius."""
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

    reader = vtkXMLPolyDataReader()
    reader.SetFileName(str(path))
    reader.Update()
    data = reader.GetOutput()
    if data.GetNumberOfPoints() == 0:
        raise ValueError(f"{path}: no particles")
    xyz = vtk_to_numpy(data.GetPoints().GetData())
    radius = vtk_to_numpy(data.GetPointData().GetArray("radius"))
    return Snapshot(int(path.stem.rsplit("_", 1)[1]), {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2],
                                                       "radius": radius})


def run_curve(run_dir: Path) -> dict | None:
    """The image angle of each frame after the lift of one stored run, or None (no frames,
    no heap)."""
    r = json.loads((run_dir / "result.json").read_text())
    frames = sorted((int(f.stem.rsplit("_", 1)[1]), f) for f in (run_dir / "post").glob("particles_*.vtp")
                    if f.stem.rsplit("_", 1)[1].isdigit())
    phases = r.get("phases", {})
    if r.get("status") != "ok" or "lifted" not in phases or "rest" not in phases or not frames:
        return None
    if partly_standing(r):
        return None
    lifted, rested, dt = int(phases["lifted"]["step"]), int(phases["rest"]["step"]), float(r["timestep_s"])
    n_views = r["inputs"]["fidelity"]["n_views"]
    band = tuple(r["inputs"].get("flank_band") or DEFAULT_FLANK_BAND)
    final = measure_views(read_dump(run_dir / "final.dump"), None, n_views=n_views, band=band)["angle_deg"]
    curve = []
    for step, path in frames:
        if step < lifted:
            continue
        angle = measure_views(read_vtp(path), None, n_views=n_views, band=band)["angle_deg"]
        curve.append(((step - lifted) * dt, angle))
    spacing = statistics.median(b[0] - a[0] for a, b in zip(frames, frames[1:], strict=False)) if len(frames) > 1 else 1
    walls = phase_wall_times((run_dir / LOG_NAME).read_text(errors="replace"))
    share = ((walls["rest"] - walls["lifted"]) / walls["end"]
             if {"rest", "lifted", "end"} <= walls.keys() and walls["end"] > 0 else None)
    return {"run": str(run_dir), "final": final, "stored": r.get("angle_deg"), "curve": curve,
            "rest_s": (rested - lifted) * dt, "interval_s": spacing * dt, "rest_wall_share": share}


def _set_from(curve: list[tuple[float, float | None]], final: float, within: float) -> float | None:
    """The earliest frame time from which every later frame's angle lies within ``within``
    of ``final`` (frames without an angle skipped), or None."""
    angled = [(t, x) for t, x in curve if x is not None]
    start = None
    for t, x in reversed(angled):
        if abs(x - final) > within:
            break
        start = t
    return start


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("folders", nargs="+", type=Path, help="folders searched for runs (result.json) with frames")
    ap.add_argument("--within", type=float, default=1.0, help="degrees from the final angle that count as set")
    ap.add_argument("--plot", type=Path, default=None, help="a PNG of each heap's angle against the time after the lift")
    a = ap.parse_args()
    if not a.within > 0:
        ap.error(f"--within {a.within:g}: must be a positive number of degrees")
    if a.plot is not None and a.plot.suffix.lower() != ".png":
        ap.error(f"--plot {a.plot}: the plot is a PNG, so the name must end in .png")
    results = sorted(p for f in a.folders for p in (f.rglob("result.json") if f.is_dir() else []))
    curves = [c for c in (run_curve(p.parent) for p in results) if c is not None]
    if not curves:
        sys.exit(f"no heap with ParaView frames after its lift under {', '.join(map(str, a.folders))} "
                 "(run with --set fidelity.NAME.vtk='\"series\"')")
    width = curves[0]["interval_s"]
    bins: dict[int, list[float]] = {}
    for c in curves:
        for t, angle in c["curve"]:
            if angle is None:  # no flank fitted on this frame (a pile still spreading)
                continue
            bins.setdefault(int(math.floor(t / width + 1e-6)), []).append(angle - c["final"])
    rests = [c["rest_s"] for c in curves]
    print(f"{len(curves)} heaps with frames every {width:.3g} s after the lift; the rest criterion ended "
          f"their rests {min(rests):.2f}-{max(rests):.2f} s after it (median {statistics.median(rests):.2f} s)")
    margins = []
    for c in curves:
        settled = _set_from(c["curve"], c["final"], a.within)
        margin = c["rest_s"] - settled if settled is not None else None
        if margin is not None:
            margins.append(margin / c["rest_s"])
        print(f"  {c['run']}: final {c['final']:.2f} deg (stored {c['stored']:.2f}), rest {c['rest_s']:.2f} s, "
              f"{len(c['curve'])} frames, {sum(x is None for _, x in c['curve'])} without an angle; within "
              f"+-{a.within:g} deg of its final angle from "
              + (f"{settled:.2f} s on: the last {margin:.2f} s ({100 * margin / c['rest_s']:.0f} %) of its rest"
                 if settled is not None else "its last frame only"))
    if margins:
        print(f"  the share of the rest after each heap's angle was set (within +-{a.within:g} deg): "
              f"{100 * min(margins):.0f}-{100 * max(margins):.0f} %, median {100 * statistics.median(margins):.0f} % "
              f"(n = {len(margins)} heaps)")
    shares = [c["rest_wall_share"] for c in curves if c["rest_wall_share"] is not None]
    if shares:
        print(f"  the rest took {100 * min(shares):.0f}-{100 * max(shares):.0f} % of these runs' LIGGGHTS time "
              f"(by their logs' time stamps, n = {len(shares)})")
    print("  t after lift (s)   n   angle - final (deg): mean  95 % CI          sd")
    rows = []
    for k in sorted(bins):
        d = np.array(bins[k])
        if len(d) >= 2:
            half = stats.t.ppf(0.975, len(d) - 1) * d.std(ddof=1) / math.sqrt(len(d))
            lo, hi = d.mean() - half, d.mean() + half
        else:
            lo = hi = math.nan
        rows.append((k * width, len(d), d.mean(), lo, hi))
        ci = f"[{lo:+6.2f}, {hi:+6.2f}]" if len(d) >= 2 else "(n = 1)        "
        sd = f"{d.std(ddof=1):5.2f}" if len(d) >= 2 else "  -  "
        print(f"  {k * width:5.2f}-{(k + 1) * width:5.2f}     {len(d):3d}   {d.mean():+6.2f}  {ci}   {sd}")
    # the earliest bin from which every later bin with n >= 2 has its CI within +-within
    set_at = None
    for i, (t, *_) in enumerate(rows):
        later = [r for r in rows[i:] if r[1] >= 2]
        if later and all(-a.within <= r[3] and r[4] <= a.within for r in later):
            set_at = t
            break
    if set_at is None:
        print(f"no time after the lift from which every 95 % CI lies within +-{a.within:g} deg of the final angle")
    else:
        print(f"from {set_at:.2f} s after the lift on, every 95 % CI lies within +-{a.within:g} deg of the final "
              f"angle (bins of n >= 2; the rests lasted {min(rests):.2f}-{max(rests):.2f} s)")
    if a.plot is not None:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(7, 4.2))
        for c in curves:
            ts, angs = zip(*[(t, x) for t, x in c["curve"] if x is not None], strict=True)
            ax.plot(ts, np.array(angs) - c["final"], color="0.6", lw=0.8)
            ax.axvline(c["rest_s"], color="0.85", lw=0.6, zorder=0)
        ts = [r[0] + width / 2 for r in rows if r[1] >= 2]
        ax.plot(ts, [r[2] for r in rows if r[1] >= 2], color="k", lw=2, label="mean of the heaps")
        ax.fill_between(ts, [r[3] for r in rows if r[1] >= 2], [r[4] for r in rows if r[1] >= 2],
                        color="k", alpha=0.15, label="95 % CI")
        ax.axhspan(-a.within, a.within, color="tab:green", alpha=0.15, label=f"+-{a.within:g} deg")
        spread = [x - c["final"] for c in curves for _, x in c["curve"] if x is not None]
        ax.set_ylim(min(spread + [-a.within]) - 3, max(spread + [a.within]) + 3)  # the heaps, not the CIs of n = 2
        ax.set_xlabel("time after the lift (s); grey lines: where each rest ended")
        ax.set_ylabel("image angle - final angle (deg)")
        ax.set_title(f"How soon the angle is set ({len(curves)} heaps)")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(a.plot, dpi=120)
        print(f"plot: {a.plot}")


if __name__ == "__main__":
    main()
