"""What the ParaView files and the collapse movie cost per run, on real LIGGGHTS.

Runs the same point with N seeds in each output mode (vtk off, vtk states, vtk series, vtk
series with the movie), one run at a time, and prints per mode the LIGGGHTS wall time, the
time strawcal spends on the pvd and the movie, and the disk they take (mean +- sd over the
seeds). The angle must not change with the output mode (same seed, same physics). Usage:

    python benchmarks/media_cost.py --fidelity quick --seeds 3 [--modes off,states,series,movie]
        [--particle-density 118.3]
"""

import argparse
import shutil
import statistics
from pathlib import Path

from strawcal.config import load_config
from strawcal.simulate import simulate

MODES = {"off": {"vtk": "off", "movie": False}, "states": {"vtk": "states", "movie": False},
         "series": {"vtk": "series", "movie": False}, "movie": {"vtk": "series", "movie": True}}


def _size(paths) -> int:
    total = 0
    for p in paths:
        if p.is_file():
            total += p.stat().st_size
        elif p.is_dir():
            total += sum(f.stat().st_size for f in p.rglob("*") if f.is_file())
    return total


def _ms(values, fmt="{:.1f}"):
    if not values:
        return "--"
    sd = statistics.stdev(values) if len(values) > 1 else 0.0
    return f"{fmt.format(statistics.mean(values))} +- {fmt.format(sd)}"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fidelity", default="quick")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--modes", default="off,states,series,movie")
    ap.add_argument("--out", default="runs/bench_media")
    ap.add_argument("--particle-density", type=float, default=None, metavar="KG_M3",
                    help="use this particle density (density_mode particle) instead of matching the "
                         "bulk density by fill-only runs first (e.g. standard's matched 118.3)")
    a = ap.parse_args()
    modes = a.modes.split(",")
    unknown = [m for m in modes if m not in MODES]
    if unknown:
        ap.error(f"--modes {','.join(unknown)}: choose from {', '.join(MODES)}")
    root = Path(a.out)
    shutil.rmtree(root, ignore_errors=True)
    rows = {}
    for mode in modes:
        overrides = {f"fidelity.{a.fidelity}.{k}": v for k, v in MODES[mode].items()}
        if a.particle_density:
            overrides |= {"material.straw.density_mode": "particle",
                          "material.straw.density_kg_m3": a.particle_density}
        cfg = load_config(overrides=overrides)
        fid = cfg.fidelity(a.fidelity)
        walls, media, disk, whole, angles = [], [], [], [], []
        for seed in range(1, a.seeds + 1):
            out = root / mode / str(seed)
            r = simulate(cfg, {}, seed=seed, fidelity=a.fidelity, out_dir=out)
            if r.status != "ok":
                print(f"{mode} seed {seed}: {r.status} ({r.reason[:120]})")
                continue
            walls.append(r.wall_time_s)
            media.append(r.media.get("media_wall_s", 0.0))
            disk.append(_size([out / "post", out / "frames", out / "collapse.webp", out / "collapse.mp4"]) / 1e6)
            whole.append(_size([out]) / 1e6)
            angles.append(round(r.angle_deg, 4))
        rows[mode] = (walls, media, disk, whole, angles)
        print(f"{mode:>7}: vtk={fid.vtk} movie={fid.movie} every {fid.frame_interval_s:g} s; done", flush=True)
    print(f"\nfidelity {a.fidelity}, {a.seeds} seeds per mode, one run at a time (default parameters)")
    print(f"{'mode':>7} {'n':>2} {'LIGGGHTS wall s':>16} {'pvd+movie s':>12} {'outputs MB':>14} {'run dir MB':>14}  angles")
    for mode, (walls, media, disk, whole, angles) in rows.items():
        print(f"{mode:>7} {len(walls):>2} {_ms(walls):>16} {_ms(media, '{:.2f}'):>12} {_ms(disk, '{:.2f}'):>14} "
              f"{_ms(whole, '{:.2f}'):>14}  {angles}")
    same = len({tuple(v[4]) for v in rows.values()}) == 1
    print("angles identical across modes: " + ("yes" if same else "NO (the outputs changed the physics)"))


if __name__ == "__main__":
    main()
