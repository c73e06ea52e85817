"""Design tables shared by the stages: natural and coded columns, simulated or replayed
responses, and the rows an analysis can use."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from ..campaign import Evaluator
from ..config import Config
from ..errors import AnalysisError, InputError
from ..space import ParameterSpace
from ..verdict import lump_note, partly_standing
from .artifacts import RunStatus
from .common import heap_mask


def simulate_design(config: Config, space: ParameterSpace, design: pd.DataFrame, natural: np.ndarray,
                    evaluator: Evaluator, label: str, replicates: int = 1) -> pd.DataFrame:
    """The results table of ``replicates`` blocks of a design (rows of ``design``, natural
    levels ``natural``). Common random numbers across a block (one seed, so one shared
    packing), successive seeds for a point replicated within the design (the CCD centre:
    independent runs, pure error), and other seeds again for each further block
    (``strawcal.stages.replicates.block_seeds``); a ``block`` column says which."""
    from .replicates import block_seeds

    seeds, blocks = block_seeds(config, natural, replicates)
    points = [dict(zip(space.codes, map(float, row), strict=True)) for row in natural] * replicates
    results = evaluator.evaluate(points, seeds, label)
    full = pd.concat([design] * replicates, ignore_index=True)
    if replicates > 1:
        full["block"] = blocks
    return results_table(full, results)


def design_frame(space: ParameterSpace, coded: np.ndarray, extra: dict[str, Any] | None = None):
    """``run``, the natural columns (factor codes) and ``<code>_coded`` of a coded design."""
    nat = space.to_natural(coded)
    df = pd.DataFrame({"run": np.arange(1, len(coded) + 1)})
    for j, f in enumerate(space.factors):
        df[f.code] = nat[:, j]
    for j, f in enumerate(space.factors):
        df[f"{f.code}_coded"] = coded[:, j]
    for k, v in (extra or {}).items():
        df[k] = v
    return df


def replay_table(space: ParameterSpace, natural: pd.DataFrame, coded: pd.DataFrame, angle: np.ndarray,
                 extra_cols: dict | None = None) -> pd.DataFrame:
    """A results table for the rows of a responses file (status ``replayed``)."""
    df = pd.DataFrame({"run": np.arange(1, len(angle) + 1)})
    for f in space.factors:
        df[f.code] = natural[f.code].to_numpy()
    for f in space.factors:
        df[f"{f.code}_coded"] = coded[f.code].to_numpy()
    for k, v in (extra_cols or {}).items():
        df[k] = v
    df["angle"] = angle
    df["status"] = RunStatus.REPLAYED.value
    return df


def results_table(design: pd.DataFrame, results: list[dict]) -> pd.DataFrame:
    """Design rows joined with run outcomes; ``angle`` is NaN unless the run is ok, and
    ``partly_standing`` flags a lump whose angle is kept but not fitted (``usable``)."""
    rows = []
    for (_, d), r in zip(design.iterrows(), results, strict=True):
        ok = r["status"] == RunStatus.OK and r.get("angle_deg") is not None
        rows.append({**d.to_dict(), "angle": r["angle_deg"] if ok else math.nan,
                     "angle_sd": r.get("angle_sd_deg") if ok else math.nan,
                     "partly_standing": partly_standing(r),
                     "status": r["status"], "reason": r.get("reason", ""),
                     "run_id": r.get("run_id", ""), "seed": r.get("seed"),
                     "run_dir": r.get("run_dir", "")})
    return pd.DataFrame(rows)


def usable(table: pd.DataFrame, need: int, what: str) -> tuple[pd.DataFrame, list[str]]:
    """The rows an analysis fits: heaps, with an angle and not partly standing
    (``strawcal.verdict.partly_standing``: a lump's angle averages a wall and a slope), and the
    description of the others; an error if too few remain."""
    heap = heap_mask(table)
    bad = table[~heap]
    dropped = [f"run {int(r['run'])}: {lump_note(r['angle'])}" if r["angle"] == r["angle"] else
               f"run {int(r['run'])}: {r['status']} ({str(r.get('reason', ''))[:160]})"
               for _, r in bad.iterrows()]
    good = table[heap].reset_index(drop=True)
    replayed = bool((table["status"] == RunStatus.REPLAYED).any()) or len(bad) == 0
    if len(good) < need and replayed and len(bad) == 0:
        raise AnalysisError(f"the {what} analysis needs at least {need} runs with an angle, but the "
                            f"data hold {len(table)}; add rows (one per run)")
    if len(good) == 0:
        dirs = ", ".join(str(d) for d in bad.get("run_dir", [])[:3] if str(d) not in ("", "nan"))
        raise AnalysisError(f"no run of the {what} gave a heap (each failed, stood or partly stood)"
                            + (f"; see the logs in {dirs}" if dirs else "; no row has an angle"))
    if len(good) < need:
        raise AnalysisError(f"only {len(good)} of {len(table)} {what} runs gave a heap angle; the "
                            f"analysis needs at least {need}. Dropped: {'; '.join(dropped)}")
    return good, dropped


def parse_factors(text: str | None) -> list[str] | None:
    """``"C,E,G"`` -> ``["C", "E", "G"]`` (``None`` for no text)."""
    if not text:
        return None
    items = [s.strip() for s in text.split(",") if s.strip()]
    if not items:
        raise InputError(f"--factors {text!r} names no factor; use codes like C,E,G")
    if len(set(items)) != len(items):
        raise InputError(f"--factors {text!r} names a factor twice; name each once")
    return items
