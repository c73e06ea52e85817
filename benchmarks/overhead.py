"""strawcal's overhead: `strawcal simulate` against `liggghts -in` by hand on the same deck.

Usage: python benchmarks/overhead.py [--fidelity tiny] [--repeat 3]

Each repeat runs `strawcal simulate` (the console script installed beside this Python, not
a version manager's shim) and the same deck by hand with `liggghts -in` (the deck is
byte-identical for the same inputs and seed); the order alternates between repeats so that
a drifting machine speed does not favour either. Prints
both median wall times, the overhead in per cent, and how strawcal's time splits into the
LIGGGHTS run itself (result.json's wall_time_s) and strawcal's own work.
"""

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from strawcal.deck import copy_deck


def run_tool(exe: str, fidelity: str, out: Path) -> tuple[float, float]:
    """Wall time of `strawcal simulate` into ``out`` and the LIGGGHTS time inside it."""
    t = time.perf_counter()
    subprocess.run([exe, "simulate", "--fidelity", fidelity, "--seed", "5", "--out", str(out)],
                   check=True, capture_output=True)
    return time.perf_counter() - t, json.loads((out / "result.json").read_text())["wall_time_s"]


def run_hand(deck_dir: Path, hand: Path) -> float:
    """Wall time of `liggghts -in` on a copy of the deck and inputs in ``deck_dir``."""
    copy_deck(deck_dir, hand)
    t = time.perf_counter()
    subprocess.run(["liggghts", "-in", "in.repose"], cwd=hand, check=True, capture_output=True)
    return time.perf_counter() - t


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fidelity", default="tiny")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    exe = Path(sys.executable).with_name("strawcal")
    exe = str(exe) if exe.exists() else "strawcal"
    tool, raw, inside = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        first = Path(tmp) / "first"
        run_tool(exe, a.fidelity, first)  # untimed: the deck for the by-hand runs (same every time)
        for i in range(a.repeat):
            out, hand = Path(tmp) / f"run{i}", Path(tmp) / f"hand{i}"
            if i % 2:
                raw.append(run_hand(first, hand))
            t, w = run_tool(exe, a.fidelity, out)
            tool.append(t)
            inside.append(w)
            if not i % 2:
                raw.append(run_hand(first, hand))
    mt, mr, mi = statistics.median(tool), statistics.median(raw), statistics.median(inside)
    print(f"fidelity {a.fidelity}, {a.repeat} repeats ({exe}): strawcal simulate {mt:.2f} s (median; "
          f"LIGGGHTS inside it {mi:.2f} s, strawcal's own work {mt - mi:.2f} s), liggghts -in by hand "
          f"{mr:.2f} s; overhead {100 * (mt - mr) / mr:+.1f} %")
    print("  per repeat, strawcal / by hand (s): "
          + ", ".join(f"{t:.2f}/{r:.2f}" for t, r in zip(tool, raw, strict=True)))


if __name__ == "__main__":
    main()
