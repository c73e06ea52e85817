"""Mean, sd and 95 % t interval of "checkpoint minus criterion" over runs recorded by the
noise study (``--records``) and over differences given by hand (runs whose folders are gone,
from a printout). Used for the README's 10 s row at standard: seeds 1 and 2 from the
2026-12-17 printout (to 0.01 deg), seed 3 from its record:

    python benchmarks/rest_differences.py benchmarks/records/standard_seed3.json \\
        --checkpoint 2 --method image --given -0.85,0.05
"""

import argparse
import json
from pathlib import Path

from noise_study import fmt_ci  # the study's own interval (this script runs beside it)


def difference(record: dict, checkpoint: int, method: str) -> float:
    """The recorded run's angle at rest checkpoint ``checkpoint`` (1-based) minus its own."""
    cp = record["rest_checkpoints"][checkpoint - 1]
    return float(cp[f"{method}_angle_deg"]) - float(record[method]["angle_deg"])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("records", nargs="*", type=Path, help="run records written by noise_study.py --records")
    ap.add_argument("--checkpoint", type=int, default=1, help="which rest checkpoint, 1 = the first")
    ap.add_argument("--method", choices=("image", "profile"), default="image")
    ap.add_argument("--given", default="", help="more differences in deg, comma-separated (runs with no record)")
    a = ap.parse_args()
    if a.checkpoint < 1:
        ap.error(f"--checkpoint {a.checkpoint}: checkpoints count from 1")
    try:
        given = [float(v) for v in a.given.split(",") if v.strip()]
    except ValueError:
        ap.error(f"--given {a.given!r}: give differences in degrees separated by commas, e.g. -0.85,0.05")
    diffs = list(given)
    for f in a.records:
        try:
            rec = json.loads(f.read_text())
            d = difference(rec, a.checkpoint, a.method)
        except (OSError, ValueError, KeyError, IndexError, TypeError) as exc:
            ap.error(f"{f}: no {a.method} angle at checkpoint {a.checkpoint} in this run record ({exc!r})")
        print(f"{f}: seed {rec['seed']}, {a.method} {d:+.4f} deg at checkpoint {a.checkpoint} "
              f"({rec['rest_checkpoints'][a.checkpoint - 1]['time_s']:.2f} s in all)")
        diffs.append(d)
    if len(diffs) < 2:
        ap.error("an interval needs at least two differences (records and --given together)")
    print(f"{a.method}, checkpoint {a.checkpoint} minus the criterion: {fmt_ci(diffs)}")


if __name__ == "__main__":
    main()
