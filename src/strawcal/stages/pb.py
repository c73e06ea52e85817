"""Plackett-Burman screening (paper section 3.1): the design, its runs and the ANOVA."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..analysis.models import pb_anova
from ..campaign import Evaluator
from ..config import Config
from ..design.doe import plackett_burman
from ..errors import AnalysisError, ConfigError
from ..responses import read_responses
from ..space import ParameterSpace
from .artifacts import PBSummary, RunStatus
from .common import atomic_stage, heap_mask, pareto_chart, write_contact_sheet, write_csv
from .replicates import ReplicationPlan, parse_replicates, plan_replicates
from .tables import design_frame, replay_table, simulate_design, usable


def check_alpha(alpha: float) -> float:
    if isinstance(alpha, bool) or not isinstance(alpha, int | float) or not math.isfinite(alpha) \
            or not 0 < alpha < 1:
        raise ConfigError(f"--alpha {alpha!r}: a significance level must lie in (0, 1), e.g. 0.1 "
                          "(the paper's) or 0.05")
    return float(alpha)


def _narrow_for_standing(space: ParameterSpace, table: pd.DataFrame, standing: pd.Series):
    """Halve the range of the factor whose level best separates standing (wholly or partly)
    from collapsed runs.

    For each factor: (standing runs at +1) - (standing runs at -1); the factor with the
    largest |difference| loses the half of its range on the standing side.
    """
    best, score = None, 0
    for f in space.factors:
        lv = table[f"{f.code}_coded"].to_numpy()
        d = int(((lv > 0) & standing).sum() - ((lv < 0) & standing).sum())
        if abs(d) > abs(score):
            best, score = f, d
    if best is None:
        raise AnalysisError(f"{int(standing.sum())} of {len(table)} screening runs stood wholly or partly "
                            "(the column did not collapse into a heap) at high and low levels alike: the "
                            "material is too cohesive for this fidelity; lower the surface-energy range or "
                            "use a larger fidelity")
    lo, hi = (best.low, best.center) if score > 0 else (best.center, best.high)
    note = {"factor": best.code, "name": best.name, "from": [best.low, best.high], "to": [lo, hi],
            "standing_runs": int(standing.sum()), "association": score,
            "reason": f"{int(standing.sum())} runs stood wholly or partly; {score:+d} more of them at the "
                      f"{'high' if score > 0 else 'low'} level of {best.code}"}
    return space.with_range(best.code, lo, hi), note


@atomic_stage
def run_pb(config: Config, out_dir: Path, *, responses: Path | None = None, coded: bool = False,
           evaluator: Evaluator | None = None, alpha: float | None = None,
           standing_rounds: int = 2, replicates: int | str | None = None,
           center_points: int | None = None) -> PBSummary:
    """Plackett-Burman screening of all factors of the config (paper section 3.1).

    A replayed file in natural units is coded by its own two levels per factor (the
    summary's ``coding`` and ``factors`` say which); a coded file must stay within +-1.
    ``replicates`` (N or "auto"; default ``campaign.replicates``) runs the design in N
    blocks of shared seeds, and ``center_points`` (default ``campaign.pb_center_points``)
    adds centre runs to each block: the ANOVA then has a block term, a curvature term and
    pure error. A ``block`` column in a replayed file is used the same way.
    When simulating, a design in which too many columns stood is redone (at most
    ``standing_rounds`` times) with the range of the factor most associated with standing
    halved on that side; the narrowed ranges are in the summary and later stages use them.
    """
    out_dir = Path(out_dir)
    narrowed: list[dict[str, Any]] = []
    space = config.space
    alpha = check_alpha(config.campaign.significance_level if alpha is None else alpha)
    design_coded = plackett_burman(len(space))
    n_centre = config.campaign.pb_center_points if center_points is None else int(center_points)
    if n_centre < 0:
        raise ConfigError(f"--center-points {n_centre}: give 0 or more centre runs")
    if n_centre and responses is None:
        design_coded = np.vstack([design_coded, np.zeros((n_centre, len(space)))])
    spec = parse_replicates(config.campaign.replicates if replicates is None else replicates)
    plan = ReplicationPlan(1, "fixed")
    blocks = None
    dropped_notes: list[str] = []
    if responses is not None:
        resp = read_responses(responses, space, coded=coded, coded_limit=1.0, own_levels=not coded,
                              two_level=True)
        space = space.subset(list(resp.natural.columns))
        if resp.levels:
            for code, (lo, hi) in resp.levels.items():
                space = space.with_range(code, lo, hi)
            coding = f"natural units in {Path(responses).name}, coded by the file's own low and high levels"
        else:
            coding = f"coded levels in {Path(responses).name} (natural units from the config's ranges)"
        table = replay_table(space, resp.natural, resp.coded, resp.angle,
                             {"block": resp.extra["block"].to_numpy()} if "block" in resp.extra else None)
        dropped_notes = list(resp.dropped)
        if spec != 1:
            raise ConfigError("--replicates applies to simulated designs; a replayed file holds its "
                              "replicates as rows (with a 'block' column for their blocks)")
        design = table.drop(columns=["angle", "status"])
    else:
        if evaluator is None:
            raise AnalysisError("run-pb needs either --responses or a simulator")
        coding = "the config's ranges (simulated)"
        centre = np.all(design_coded == 0, axis=1)
        model = np.column_stack([np.ones(len(design_coded)), design_coded,
                                 *([centre.astype(float)] if centre.any() else [])])
        plan = plan_replicates(spec, config, space, model, evaluator, alpha, "PB")
        for round_ in range(standing_rounds + 1):
            design = design_frame(space, design_coded,
                                  {"point_type": np.where(centre, "centre", "factorial")} if centre.any() else None)
            write_csv(out_dir / "design.csv", design)
            label = "PB" if round_ == 0 else f"PB (narrowed {round_})"
            table = simulate_design(config, space, design, space.to_natural(design_coded), evaluator, label,
                                    plan.replicates)
            n_ok = int(heap_mask(table).sum())
            standing = (table["status"] == RunStatus.STANDING) | table["partly_standing"]
            if n_ok >= len(space) + 2 or not standing.any() or round_ == standing_rounds:
                break
            space, note = _narrow_for_standing(space, table, standing)
            narrowed.append(note)
            write_csv(out_dir / f"results_round{round_ + 1}.csv", table)
    write_csv(out_dir / "design.csv", design)
    write_csv(out_dir / "results.csv", table)
    write_contact_sheet(out_dir, table.to_dict("records"), "Plackett-Burman: the final piles")
    good, dropped = usable(table, len(space) + 2, "Plackett-Burman")
    coded_cols = good[[f"{c}_coded" for c in space.codes]].copy()
    coded_cols.columns = space.codes
    if "block" in good and good["block"].nunique() > 1:
        blocks = good["block"].to_numpy()
    res = pb_anova(coded_cols, good["angle"].to_numpy(), alpha, blocks=blocks)
    write_csv(out_dir / "anova.csv", res.anova)
    pvals = res.anova.set_index("source")["p"]
    pareto_chart(res.effects, pvals, alpha, out_dir / "pareto.png",
                 {f.code: f.name for f in space.factors})
    summary = PBSummary(
        source=str(responses) if responses else "simulated", coding=coding,
        factors={f.code: {"name": f.name, "low": f.low, "high": f.high} for f in space.factors},
        n_runs=int(len(table)), n_used=int(len(good)),
        n_standing=int((table["status"] == RunStatus.STANDING).sum()),
        n_partly_standing=int(table["partly_standing"].sum()) if "partly_standing" in table else 0,
        alpha=alpha,
        effects=res.effects.to_dict(), coefficients_coded=res.coefficients.to_dict(),
        p_values={c: float(pvals[c]) for c in space.codes}, ranking=res.ranking,
        significant=res.significant, r2=res.r2, adj_r2=res.adj_r2,
        model=res.anova.iloc[0][["sum_sq", "df", "mean_sq", "F", "p"]].to_dict(),
        dropped=dropped + dropped_notes, narrowed=narrowed,
        replication={**plan.to_json(), "blocks_in_anova": blocks is not None,
                     "center_points": int((np.abs(coded_cols.to_numpy()) < 1e-9).all(axis=1).sum())},
        curvature=_curvature(res.anova))
    summary.write(out_dir)
    return summary


def largest_significant(pb: PBSummary, most: int) -> list[str]:
    """PB's significant factors, largest effect first, at most ``most`` of them
    (``campaign.max_surface_factors`` for steepest ascent, the CCD and BO)."""
    return [c for c in pb.ranking if c in pb.significant][:most]


def screened_space(config: Config, pb: PBSummary) -> ParameterSpace:
    """The config's space with the (possibly narrowed, or replayed) ranges PB screened."""
    space = config.space
    for code, f in pb.factors.items():
        g = space.factor(code)
        if (f["low"], f["high"]) != (g.low, g.high):
            space = space.with_range(code, f["low"], f["high"])
    return space


def _curvature(anova: pd.DataFrame) -> dict[str, float] | None:
    """The curvature row of a PB ANOVA with centre points (None without them)."""
    rows = anova[anova["source"] == "Curvature"]
    if rows.empty:
        return None
    r = rows.iloc[0]
    return {"sum_sq": float(r["sum_sq"]), "F": float(r["F"]), "p": float(r["p"])}
