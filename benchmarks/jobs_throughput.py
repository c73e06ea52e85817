"""Does a second run at a time pay at a given fidelity? LIGGGHTS' own step rates, by hand.

The same deck (the default parameters, one seed) runs with ``liggghts -in`` once alone and
twice side by side, each time for ``--window`` seconds of wall time, then it is stopped.
Each run's rate is read from LIGGGHTS' ``Loop time of T on 1 procs for N steps`` lines over
the same steps (the thermo blocks that every run of the window finished; the runs are the
same deck, so block k is the same work in each). Alone and side by side alternate
(``--repeat`` pairs, in alternating order), because this VM's speed drifts by 10-20 % over
minutes. It prints the steps per second of each run and the throughput of two at a time
against one: below 1, a second run at a time costs more than it gives (memory-bound: two
processes share the caches and the memory bus).

The window lies in the fill, which each run starts with. The particle density is given
(``--density``) instead of matched: the bulk match takes two fill-only steps, and the rate
barely depends on it (the timestep does; the figures are steps per second).

    python benchmarks/jobs_throughput.py --fidelity standard [--window 150] [--repeat 2]
"""

import argparse
import re
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from strawcal.config import load_config
from strawcal.deck import DECK_NAME, copy_deck, write_deck
from strawcal.errors import ConfigError
from strawcal.simulate import prepare_run

LOOP = re.compile(r"^Loop time of ([0-9.eE+-]+) on \d+ procs for (\d+) steps")


def blocks(log: Path) -> list[tuple[float, int]]:
    """(seconds, steps) of each finished run block in a LIGGGHTS log."""
    if not log.is_file():
        return []
    return [(float(m[1]), int(m[2])) for m in map(LOOP.match, log.read_text(errors="replace").splitlines()) if m]


def window(dirs: list[Path], seconds: float) -> list[list[tuple[float, int]]]:
    """Run the decks in ``dirs`` side by side for ``seconds``, stop them, return their blocks."""
    procs = [subprocess.Popen(["liggghts", "-in", DECK_NAME, "-log", "log.window"], cwd=d,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for d in dirs]
    time.sleep(seconds)
    for p in procs:
        p.terminate()
    for p in procs:
        p.wait()
    return [blocks(d / "log.window") for d in dirs]


def rate(b: list[tuple[float, int]], k: int) -> float:
    """Steps per second over blocks 1..k (block 0 is the one-step set-up run)."""
    return sum(n for _, n in b[1:k]) / sum(t for t, _ in b[1:k])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fidelity", default="standard", help="fidelity of the deck (tiny, quick, standard)")
    ap.add_argument("--seed", type=int, default=3, help="seed of the deck")
    ap.add_argument("--density", type=float, default=118.34,
                    help="particle density in kg/m3 (default: what the bulk match finds at standard)")
    ap.add_argument("--window", type=float, default=150.0, help="wall seconds per window")
    ap.add_argument("--repeat", type=int, default=2, help="pairs of windows (alone, side by side)")
    a = ap.parse_args()
    if not (a.window > 0 and a.repeat >= 1 and a.density > 0):
        ap.error(f"--window {a.window}, --repeat {a.repeat}, --density {a.density}: each must be positive")
    try:
        load_config().fidelity(a.fidelity)  # names the known fidelities if this is none of them
        cfg = load_config(overrides={"material.straw.density_mode": "particle",
                                     "material.straw.density_kg_m3": a.density,
                                     f"fidelity.{a.fidelity}.vtk": "off", f"fidelity.{a.fidelity}.movie": False})
        spec, run_id, _ = prepare_run(cfg, {}, a.seed, a.fidelity)
    except ConfigError as exc:
        ap.error(f"--fidelity {a.fidelity} --seed {a.seed} --density {a.density}: {exc}")
    runs = []  # (window, at a time, the blocks of each run)
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "deck"
        src.mkdir()
        ctx = write_deck(src, cfg, spec, run_id)
        for i in range(a.repeat):
            for mode in ((1, 2) if i % 2 == 0 else (2, 1)):
                dirs = [copy_deck(src, Path(tmp) / f"w{i}_{mode}_{j}") for j in range(mode)]
                runs.append((i + 1, mode, window(dirs, a.window)))
                print(f"window {i + 1}, {mode} at a time: {', '.join(str(len(b) - 1) for b in runs[-1][2])}"
                      " thermo blocks", flush=True)
    k = min(len(b) for *_, got in runs for b in got)  # the blocks that every run finished
    if k < 3:
        ap.error(f"--window {a.window}: too short for two thermo blocks side by side; give more seconds")
    alone, side = [], []
    for i, mode, got in runs:
        rates = [rate(b, k) for b in got]
        (alone if mode == 1 else side).append(rates)
        print(f"window {i}, {mode} at a time: {' and '.join(f'{r:.1f}' for r in rates)} steps/s a run")
    one = [r[0] for r in alone]
    two = [sum(r) for r in side]
    print(f"\n{a.fidelity}, seed {a.seed}, {ctx['timestep']:.4g} s a step, the first "
          f"{sum(n for _, n in runs[0][2][0][1:k])} steps of the fill:"
          f" alone {statistics.mean(one):.1f} steps/s ({', '.join(f'{x:.1f}' for x in one)}); two at a time "
          f"{statistics.mean(two) / 2:.1f} steps/s per run ({', '.join(f'{x / 2:.1f}' for x in two)})")
    print(f"throughput of two at a time against one: {statistics.mean(two) / statistics.mean(one):.2f} "
          f"(per window pair: {', '.join(f'{t / o:.2f}' for t, o in zip(two, one, strict=True))}; n = {a.repeat})")


if __name__ == "__main__":
    main()
