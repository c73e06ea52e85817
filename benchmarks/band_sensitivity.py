"""How much the image angle of stored heaps depends on the height band of the flank fit.

The paper fitted a line to "boundary coordinates extracted using Origin's Digitizer tool"
(section 2.2.6) and does not say which part of the flank it took; strawcal fits 20-80 % of
the pile's height. This re-renders the silhouettes of finished runs from their
``final.dump`` (the views ``strawcal simulate`` measured, same azimuths and scale), fits each
band with the same extractor and prints per band the heaps' mean angle, sd, n and 95 % CI,
and the paired difference from the 20-80 % band with its 95 % CI (a t interval on the
per-heap differences). Heaps only: runs that stood, partly stood (two or more flanks
steeper than 70 degrees at 20-80 %), failed or blew up (``strawcal.runner.stored_instability``)
are left out and counted. Reads and renders only; the store is not changed. Usage:

    python benchmarks/band_sensitivity.py runs/probe_standard_corner_mu1 [MORE_FOLDERS ...]
        [--fidelity standard] [--bands 0,1 0.1,0.9 0.2,0.8 0.3,0.7 0,0.5 0.5,1]
"""

import argparse
import json
import statistics
from pathlib import Path

import numpy as np

from strawcal.config import DEFAULT_FLANK_BAND as DEFAULT_BAND
from strawcal.dump import read_dump
from strawcal.errors import InputError
from strawcal.render import measure_views
from strawcal.runner import LOG_NAME, stored_instability
from strawcal.store import stored_results
from strawcal.verdict import ci95_half_width, partly_standing


def _band(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"band {text!r} must look like LOW,HIGH (0,1 or 0.2,0.8)") from None
    if not 0.0 <= lo < hi <= 1.0:
        raise argparse.ArgumentTypeError(f"band {text!r} must satisfy 0 <= LOW < HIGH <= 1")
    return lo, hi


def _mean_ci(values: list[float]) -> tuple[float, float, float, float]:
    """(mean, sd, CI low, CI high) with a t interval at 95 %."""
    m, sd = statistics.fmean(values), statistics.stdev(values)
    half = ci95_half_width(sd, len(values))
    return m, sd, m - half, m + half


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", type=Path, nargs="+", help="campaign folders or folders of simulate outputs")
    ap.add_argument("--fidelity", default=None, help="only this fidelity")
    ap.add_argument("--bands", type=_band, nargs="+",
                    default=[(0.0, 1.0), (0.1, 0.9), DEFAULT_BAND, (0.3, 0.7), (0.0, 0.5), (0.5, 1.0)],
                    help="height bands LOW,HIGH as fractions of the pile height")
    a = ap.parse_args()
    bands = list(dict.fromkeys([DEFAULT_BAND, *a.bands]))
    try:
        files = stored_results(a.folders)
    except InputError as exc:
        ap.error(str(exc))
    angles: dict[tuple[float, float], list[float]] = {b: [] for b in bands}
    left_out: dict[str, int] = {}
    stored_diffs = []
    for f in files:
        run = json.loads(f.read_text())
        if a.fidelity and run["fidelity"] != a.fidelity:
            continue
        dump = f.parent / "final.dump"
        why = None
        if run["status"] != "ok" or run.get("angle_deg") is None:
            why = run["status"]
        elif stored_instability(f.parent / LOG_NAME) is not None:
            why = "blew up"
        elif not dump.is_file():
            why = "no final.dump"
        if why is None:
            snap = read_dump(dump)
            n_views = len((run.get("image") or {}).get("views") or []) or run["inputs"]["fidelity"]["n_views"]
            per_band = {b: measure_views(snap, None, n_views=n_views, band=b) for b in bands}
            if partly_standing({**run, "image": per_band[DEFAULT_BAND]}):
                why = "partly standing"
            elif any(m["angle_deg"] is None for m in per_band.values()):
                why = "a band could not be measured"
        if why is not None:
            left_out[why] = left_out.get(why, 0) + 1
            continue
        for b in bands:
            angles[b].append(per_band[b]["angle_deg"])
        if run.get("angle_method") == "image" and run.get("image"):
            stored_diffs.append(abs(per_band[DEFAULT_BAND]["angle_deg"] - run["angle_deg"]))
        print(f"{f.parent}: " + ", ".join(f"{100 * lo:g}-{100 * hi:g} % {per_band[(lo, hi)]['angle_deg']:.2f}"
                                          for lo, hi in bands), flush=True)
    n = len(angles[DEFAULT_BAND])
    skipped = ", ".join(f"{k} {v}" for k, v in sorted(left_out.items())) or "none"
    print(f"\n{n} heaps (left out: {skipped})")
    if stored_diffs:
        print(f"re-rendered 20-80 % against the stored image angle: largest difference "
              f"{max(stored_diffs):.3g} deg over {len(stored_diffs)} runs")
    if n < 2:
        print("fewer than two heaps: no intervals")
        return
    ref = np.array(angles[DEFAULT_BAND])
    print("band of the pile height | mean +- sd | 95 % CI | paired difference from 20-80 % (95 % CI)")
    for lo, hi in bands:
        m, sd, low, high = _mean_ci(angles[(lo, hi)])
        line = f"{100 * lo:g}-{100 * hi:g} % | {m:.2f} +- {sd:.2f} deg | {low:.2f}-{high:.2f} deg"
        if (lo, hi) != DEFAULT_BAND:
            d = list(np.array(angles[(lo, hi)]) - ref)
            dm, _, dlow, dhigh = _mean_ci(d)
            line += f" | {dm:+.2f} deg ({dlow:+.2f} to {dhigh:+.2f})"
        print(line)


if __name__ == "__main__":
    main()
