"""Local parallel speed-up and Dask overhead on real LIGGGHTS tiny runs.

8 tiny runs (different seeds) with 1 local worker and with 2 local workers, repeated in
alternating order, then 2 local workers and a Dask LocalCluster of 2 workers back to back
(fresh run folders each time). Prints the wall times, the 2-worker/1-worker ratios and
their median, and Dask's extra seconds per run. As a hardware baseline it then
runs the same 8 decks by hand (`liggghts -in`, no strawcal), one at a time and two at a
time: the ratio of those is what two LIGGGHTS processes on this machine allow at best.
Run it on an otherwise idle machine:
python benchmarks/parallel_speedup.py [--runs 8] [--repeat 3]
"""

import argparse
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from strawcal.campaign import Evaluator
from strawcal.config import load_config
from strawcal.deck import copy_deck


def cpu_times() -> list[int]:
    """The aggregate line of /proc/stat (user nice system idle iowait irq softirq steal ...)."""
    try:
        with open("/proc/stat") as fh:
            return [int(v) for v in fh.readline().split()[1:]]
    except OSError:  # not Linux
        return []


def steal_percent(before: list[int], after: list[int]) -> float:
    """CPU time the hypervisor gave to other guests, in % of all CPU time in between."""
    if len(before) < 8 or len(after) < 8:
        return float("nan")
    d = [b - a for a, b in zip(before, after, strict=False)]
    return 100.0 * d[7] / max(1, sum(d[:8]))


STEAL: list[float] = []


def timed(cfg, root: Path, n: int, **kw) -> float:
    ev = Evaluator(cfg, root, fidelity="tiny", render_views=True, **kw)
    t, c = time.perf_counter(), cpu_times()
    res = ev.evaluate([{"G": 0.02}] * n, list(range(100, 100 + n)), "bench")
    wall = time.perf_counter() - t
    STEAL.append(steal_percent(c, cpu_times()))
    bad = [r["status"] for r in res if r["status"] not in ("ok", "standing")]
    if bad:
        print(f"  warning: {len(bad)} runs did not finish ok: {bad}")
    return wall


def by_hand(run_dirs: list[Path], root: Path, jobs: int) -> float:
    """Wall time of the decks run with `liggghts -in`, ``jobs`` processes at a time."""
    dirs = [copy_deck(src, root / f"hand{jobs}_{i}") for i, src in enumerate(run_dirs)]
    t = time.perf_counter()
    running: list[subprocess.Popen] = []
    for d in dirs:
        while len(running) >= jobs:
            running.pop(0).wait()
        running.append(subprocess.Popen(["liggghts", "-in", "in.repose"], cwd=d,
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    for p in running:
        p.wait()
    return time.perf_counter() - t


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=8)
    ap.add_argument("--repeat", type=int, default=3,
                    help="pairs of 1-worker and 2-worker batches, in alternating order")
    a = ap.parse_args()
    cfg = load_config()
    ratios = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(a.repeat):
            # fresh folders every time; alternate the order so that a drifting machine
            # speed (this VM's varies by 10-20 % over minutes) does not favour either
            order = (1, 2) if i % 2 == 0 else (2, 1)
            t = {j: timed(cfg, Path(tmp) / f"r{i}_{j}", a.runs, jobs=j) for j in order}
            ratios.append(t[2] / t[1])
            print(f"repeat {i + 1}: 1 local worker {t[1]:.1f} s, 2 local workers {t[2]:.1f} s "
                  f"(ratio {ratios[-1]:.2f})", flush=True)
        t2 = timed(cfg, Path(tmp) / "two", a.runs, jobs=2)
        td = timed(cfg, Path(tmp) / "dask", a.runs, jobs=2, executor="dask")
        decks = sorted(p for p in (Path(tmp) / "r0_1" / "runs").iterdir() if p.is_dir())
        h1 = by_hand(decks, Path(tmp), 1)
        h2 = by_hand(decks, Path(tmp), 2)
    print(f"{a.runs} tiny runs, 2 local workers / 1 local worker: median ratio "
          f"{statistics.median(ratios):.2f} over {a.repeat} repeats ({', '.join(f'{r:.2f}' for r in ratios)})")
    print(f"Dask LocalCluster with 2 workers {td:.1f} s against 2 local workers {t2:.1f} s run just "
          f"before it: Dask adds {(td - t2) / a.runs:+.2f} s per run, cluster start-up included")
    print(f"the same {len(decks)} decks by hand: 1 at a time {h1:.1f} s, 2 at a time {h2:.1f} s "
          f"(ratio {h2 / h1:.2f}: what two LIGGGHTS processes on this machine allow)")
    print("CPU steal time (other guests of the host) per strawcal batch, in order: "
          + ", ".join(f"{x:.0f} %" for x in STEAL) + "; batches with much steal are not comparable")


if __name__ == "__main__":
    main()
