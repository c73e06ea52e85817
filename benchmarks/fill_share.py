"""How much of a run the fill takes: steps and LIGGGHTS loop time up to the settled fill.

    python benchmarks/fill_share.py runs/probe_standard_corner_mu13_g012_dt010

For each finished run folder below the given ones (a ``result.json`` beside a
``log.liggghts`` with a ``STRAWCAL phase=settled`` line; a run still going is left out), it
sums the "Loop time of T on 1 procs for N steps" lines before the settled fill and over the
whole log, and prints the fill's share of the steps and of the loop time per run and over
all runs. The loop time leaves out LIGGGHTS' start, the dumps and the measurement, so it is a
floor on a run's wall. This is the figure behind the fill step of
``fidelity.NAME.fill_timestep_rayleigh_fraction`` (README, "Fidelity profiles").

Where a run filled at a step of its own (``fill_timestep_s`` in its ``result.json``), it also
prints the step ratio: the steps the run took over those its simulated time takes at its main
step throughout (``simulated_time_s / timestep_s``), per run and as a mean with its 95 % CI
over the runs: the cost of a run against the same deck without the fill's own step.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np
from scipy import stats

LOOP = re.compile(r"Loop time of ([0-9.eE+-]+) on \d+ procs for (\d+) steps")


def shares(log: Path) -> tuple[float, int, float, int] | None:
    """(fill loop seconds, fill steps, total loop seconds, total steps), or None without a
    settled fill."""
    fill = None
    t = n = 0
    for line in log.read_text(errors="replace").splitlines():
        if m := LOOP.search(line):
            t, n = t + float(m.group(1)), n + int(m.group(2))
        elif "STRAWCAL phase=settled" in line and not line.lstrip().startswith("print"):
            fill = (t, n)
    return None if fill is None or not n else (fill[0], fill[1], t, n)


def step_ratio(result: Path, steps: int) -> float | None:
    """``steps`` over the steps of the run's simulated time at its main step, or None where
    the run had no fill step of its own (a run whose fill blew up at its own step and was run
    again at the main step throughout keeps the rerun: its fill step is the main one)."""
    r = json.loads(result.read_text())
    if not r.get("fill_timestep_s") or not r.get("timestep_s") or not r.get("simulated_time_s"):
        return None
    if r["fill_timestep_s"] <= r["timestep_s"]:
        return None
    return steps / (r["simulated_time_s"] / r["timestep_s"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("folders", nargs="+", type=Path)
    a = ap.parse_args(argv)
    rows, ratios = [], []
    for folder in a.folders:
        if not folder.is_dir():
            ap.error(f"{folder} is not a folder")
        for log in sorted(folder.rglob("log.liggghts")):
            if ({"blown_up", "blown_up_fill"} & set(log.parts)  # attempts kept beside a rerun
                    or not (log.parent / "result.json").is_file() or (s := shares(log)) is None):
                continue
            rows.append(s)
            line = (f"{log.parent}: fill {s[1]} of {s[3]} steps ({100 * s[1] / s[3]:.1f} %), "
                    f"{s[0]:.0f} of {s[2]:.0f} s of loop time ({100 * s[0] / s[2]:.1f} %)")
            if (r := step_ratio(log.parent / "result.json", s[3])) is not None:
                ratios.append(r)
                line += f"; {r:.3f} times the steps at the main step throughout"
            print(line)
    if not rows:
        print("no finished run with a settled fill below those folders", file=sys.stderr)
        return 1
    ft, fn, tt, tn = (sum(r[i] for r in rows) for i in range(4))
    print(f"over {len(rows)} runs: the fill takes {100 * fn / tn:.1f} % of the steps and "
          f"{100 * ft / tt:.1f} % of the loop time")
    if len(ratios) > 1:
        r = np.array(ratios)
        half = stats.t.ppf(0.975, len(r) - 1) * r.std(ddof=1) / np.sqrt(len(r))
        print(f"over {len(r)} runs with a fill step of their own: {r.mean():.3f} times the steps "
              f"(range {r.min():.3f}-{r.max():.3f}, 95 % CI of the mean {r.mean() - half:.3f}-"
              f"{r.mean() + half:.3f}) that their simulated time takes at their main step")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
