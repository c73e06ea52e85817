"""strawcal's overhead: `strawcal simulate` against `liggghts -in` by hand on the same deck.

Usage: python benchmarks/overhead.py [--fidelity tiny] [--repeat 3]
Prints both wall times and the overhead in per cent.
"""

import argparse
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fidelity", default="tiny")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    tool, raw = [], []
    for _ in range(a.repeat):
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "run"
            t = time.perf_counter()
            subprocess.run(["strawcal", "simulate", "--fidelity", a.fidelity, "--seed", "5",
                            "--out", str(out)], check=True, capture_output=True)
            tool.append(time.perf_counter() - t)
            hand = Path(tmp) / "hand"
            hand.mkdir()
            for f in out.iterdir():
                if f.suffix in (".repose", ".multisphere", ".stl"):
                    shutil.copy(f, hand / f.name)
            t = time.perf_counter()
            subprocess.run(["liggghts", "-in", "in.repose"], cwd=hand, check=True, capture_output=True)
            raw.append(time.perf_counter() - t)
    mt, mr = statistics.median(tool), statistics.median(raw)
    print(f"fidelity {a.fidelity}, {a.repeat} repeats: strawcal simulate {mt:.2f} s (median), "
          f"liggghts -in by hand {mr:.2f} s; overhead {100 * (mt - mr) / mr:+.1f} %")


if __name__ == "__main__":
    main()
