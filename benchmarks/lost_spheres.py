"""How many spheres stored runs lost out of the domain: the figures behind the runner's rule.

The deck ignores lost atoms, so a simulation that blows up ends "normally" with part of its
spheres gone. ``strawcal.runner`` records a run as unstable when it lost more than
``LOST_SHARE_UNSTABLE`` of the most spheres it held (the strike-off's removals not counted,
``strawcal.runner.lost_spheres``). This script reads every ``log.liggghts`` under the folders
or files given and prints how many logs it read, the largest share lost by a log the rule
passes, the shares' distribution, and each log the rule flags, with where the runner's watch
on a running log (``strawcal.runner._LogWatch``) stops such a run: LIGGGHTS flushes its log at
the end of each ``run`` command, so at the latest there, after the run in which the count fell;
and how long, by the log's own time stamps, the run went on after that point. Usage:

    python benchmarks/lost_spheres.py runs [more folders or log files ...]
"""

import argparse
import sys
from pathlib import Path

from strawcal.runner import LOST_SHARE_UNSTABLE, SphereLedger, blew_up, log_stamp, lost_spheres


def watch_stop(text: str) -> tuple[int, float] | None:
    """The step at which the watch stops a blown-up log (the end of the run in which it blew
    up, where LIGGGHTS flushes the log) and the seconds the log went on after it, or None."""
    ledger, stop, last = SphereLedger(), None, None
    for line in text.splitlines():
        ledger.feed(line)
        if (t := log_stamp(line)) is not None:
            last = t
            if stop is None and ledger.blown_up and line.startswith("Loop time"):
                stop = (ledger.step, t)
    if stop is None or last is None:
        return None
    return stop[0], (last - stop[1]).total_seconds()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("paths", nargs="+", type=Path, help="folders (searched for log.liggghts) or log files")
    a = ap.parse_args()
    logs = []
    for p in a.paths:
        if p.is_dir():
            logs += sorted(p.rglob("log.liggghts"))
        elif p.is_file():
            logs.append(p)
        else:
            ap.error(f"{p} is neither a folder nor a file")
    rows = []
    for log in logs:
        lost, peak = lost_spheres(log.read_text(errors="replace"))
        if peak:
            rows.append((lost / peak, lost, peak, log, blew_up(lost, peak)))
    if not rows:
        sys.exit(f"no LIGGGHTS log with a thermo table under {', '.join(map(str, a.paths))}")
    passed = [r[:4] for r in rows if not r[4]]
    flagged = [r[:4] for r in rows if r[4]]
    print(f"{len(rows)} logs; the rule (more than {100 * LOST_SHARE_UNSTABLE:g} % of the spheres lost) "
          f"flags {len(flagged)}")
    if passed:
        share, lost, peak, log = max(passed)
        print(f"  largest loss it passes: {lost} of {peak} spheres ({100 * share:.2f} %), {log}")
        for upto in (0.0, 0.001, 0.01, LOST_SHARE_UNSTABLE):
            n = sum(r[0] <= upto for r in passed)
            print(f"  lost at most {100 * upto:g} %: {n} logs")
    saved = []
    for share, lost, peak, log in sorted(flagged, reverse=True):
        print(f"  FLAGGED {lost} of {peak} spheres ({100 * share:.1f} %): {log}")
        if (stop := watch_stop(log.read_text(errors="replace"))) is not None:
            saved.append(stop[1])
            print(f"    the watch stops it at step {stop[0]}; the log went on {stop[1]:.0f} s after that")
    if saved:
        print(f"  the watch would have cut {sum(saved):.0f} s of LIGGGHTS time from the {len(saved)} "
              f"flagged logs ({min(saved):.0f}-{max(saved):.0f} s each)")


if __name__ == "__main__":
    main()
