"""Shared stage plumbing: the staged output folder, CSV writing and figures."""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from ..store import atomic_write_text, staged_dir  # noqa: E402
from ..verdict import partly_standing  # noqa: E402


def atomic_stage(fn=None, *, simulates: bool = True):
    """Run a stage ``fn(config, out_dir, ...)`` into a staged folder (``store.staged_dir``):
    its outputs replace the previous ones only when it completes. A failed stage keeps its
    partial outputs in ``<name>.failed/`` only when it simulated: a replay (``responses=``)
    or a stage that never simulates (``simulates=False``) derives them from its input files
    alone, so a refused file leaves nothing behind."""
    if fn is None:
        return functools.partial(atomic_stage, simulates=simulates)

    @functools.wraps(fn)
    def wrapper(config, out_dir, *args, **kwargs):
        keep = simulates and kwargs.get("responses") is None
        with staged_dir(Path(out_dir), keep_failed=keep) as tmp:
            return fn(config, tmp, *args, **kwargs)
    return wrapper


def failed_dir(out_dir: Path) -> Path:
    """Where a stage writing into ``out_dir`` leaves its outputs if it fails (for messages)."""
    out_dir = Path(out_dir)
    name = out_dir.name
    if name.startswith(".") and name.endswith(".partial"):
        return out_dir.with_name(name[1:-len(".partial")] + ".failed")
    return out_dir


def write_contact_sheet(out_dir: Path, rows: list[dict[str, Any]], title: str) -> Path | None:
    """``contact_sheet.png``: every final pile of a stage with its angle (``strawcal.media``);
    ``rows`` are results-table rows (``run_dir``, ``angle``, ``status``, ``partly_standing`` and
    a label column)."""
    from ..media import CONTACT_SHEET, contact_sheet

    def label(i: int, row: dict[str, Any]) -> str:
        for key, text in (("run", "run"), ("simulation", "sim"), ("seed", "seed")):
            if key in row and row[key] == row[key]:
                tail = f" b{int(row['block'])}" if "block" in row and row["block"] == row["block"] else ""
                return f"{text} {int(row[key])}{tail}"
        return f"#{i + 1}"
    entries = [{"label": label(i, r), "run_dir": r.get("run_dir") or "", "angle": r.get("angle"),
                "status": r.get("status", ""), "partly_standing": bool(r.get("partly_standing"))}
               for i, r in enumerate(rows)]
    return contact_sheet(entries, Path(out_dir) / CONTACT_SHEET, title)


def history_row(r: dict[str, Any]) -> dict[str, Any]:
    """A finished run's outcome as a search's ``history.csv`` keeps it: ``status``, the
    ``angle`` (NaN without one) and whether the column ``partly_standing`` (its angle is kept,
    but the search's model takes heaps only: ``heap_mask``)."""
    ok = r["status"] == "ok" and r.get("angle_deg") is not None
    return {"status": r["status"], "angle": r["angle_deg"] if ok else np.nan,
            "partly_standing": partly_standing(r)}


def heap_mask(table: pd.DataFrame) -> pd.Series:
    """The rows of a search's history or a design's results that collapsed into a heap: an
    angle, not a lump (a table without a ``partly_standing`` column, a replay, has none)."""
    lump = table["partly_standing"].astype(bool) if "partly_standing" in table else False
    return table["angle"].notna() & ~lump


def write_csv(path: Path, df: pd.DataFrame) -> None:
    atomic_write_text(path, df.to_csv(index=False, float_format="%.10g"))


def savefig(fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def pareto_chart(effects: pd.Series, pvalues: pd.Series, alpha: float, path: Path, labels: dict):
    order = effects.abs().sort_values(ascending=True).index
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    colors = ["tab:red" if pvalues[k] < alpha else "tab:gray" for k in order]
    ax.barh([f"{k}: {labels.get(k, k)}" for k in order], effects[order].abs(), color=colors)
    for i, k in enumerate(order):
        ax.text(abs(effects[k]), i, f" {'+' if effects[k] >= 0 else '-'} (p={pvalues[k]:.3f})",
                va="center", fontsize=8)
    ax.set_xlabel("|effect| on the repose angle (deg, high minus low)")
    ax.set_title(f"Plackett-Burman effects (red: p < {alpha:g})")
    savefig(fig, path)


def line_plot(x, ys: dict[str, Any], xlabel: str, ylabel: str, title: str, path: Path,
              hline: float | None = None):
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, y in ys.items():
        ax.plot(x, y, marker="o", label=name)
    if hline is not None:
        ax.axhline(hline, color="k", ls="--", lw=1, label=f"target {hline:g}")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    savefig(fig, path)


def predicted_vs_actual(actual, predicted: dict[str, Any], path: Path, title: str):
    fig, ax = plt.subplots(figsize=(4.8, 4.6))
    lo = float(np.min([np.min(actual), *[np.min(p) for p in predicted.values()]]))
    hi = float(np.max([np.max(actual), *[np.max(p) for p in predicted.values()]]))
    pad = 0.05 * (hi - lo + 1e-9)
    ax.plot([lo - pad, hi + pad], [lo - pad, hi + pad], "k--", lw=1)
    for name, p in predicted.items():
        ax.scatter(actual, p, label=name, s=22)
    ax.set_xlabel("actual angle (deg)")
    ax.set_ylabel("predicted angle (deg)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    savefig(fig, path)
