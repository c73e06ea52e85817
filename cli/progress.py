"""Progress display for batches of runs: a live line on a terminal, log lines otherwise."""

from __future__ import annotations

import sys

import click


def _fmt_eta(seconds):
    if seconds is None:
        return "ETA --"
    m, s = divmod(int(seconds), 60)
    return f"ETA {m}m{s:02d}s" if m else f"ETA {s}s"


def printer(quiet: bool = False):
    """A callback(progress, result) for strawcal.campaign.Evaluator."""
    live = sys.stderr.isatty() and not quiet

    def report(prog, result):
        width = 24
        filled = int(width * prog.done / max(prog.total, 1))
        head = (f"{prog.label}: [{'#' * filled}{'.' * (width - filled)}] {prog.done}/{prog.total}"
                f" done, {prog.failed} failed, {prog.reused} reused, {_fmt_eta(prog.eta_s)}")
        if result is None:
            line = head
        else:
            ang = result.get("angle_deg")
            bulk = result.get("bulk_density_kg_m3")
            what = (f"{ang:.2f} deg" if ang is not None else
                    f"fill {bulk:.1f} kg/m3" if bulk is not None and result["status"] == "ok" else
                    result.get("reason", "")[:80])
            line = f"{head} | run {result.get('run_id', '')[:8]} {result['status']}: {what}"
        if live:
            click.echo("\r\033[K" + line, err=True, nl=prog.done == prog.total and result is not None)
        else:
            click.echo(line, err=True)

    return report
