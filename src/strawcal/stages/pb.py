"""Plackett-Burman screening (paper section 3.1): the design, its runs and the ANOVA."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pandas as pd

from ..analysis.models import pb_anova
from ..campaign import Evaluator
from ..config import Config
from ..design.doe import plackett_burman
from ..errors import AnalysisError, ConfigError
from ..responses import read_responses
from ..space import ParameterSpace
from .artifacts import PBSummary, RunStatus
from .common import atomic_stage, pareto_chart, write_csv
from .tables import design_frame, replay_table, results_table, simulate_design, usable


def check_alpha(alpha: float) -> float:
    if isinstance(alpha, bool) or not isinstance(alpha, int | float) or not math.isfinite(alpha) \
            or not 0 < alpha < 1:
        raise ConfigError(f"--alpha {alpha!r}: a significance level must lie in (0, 1), e.g. 0.1 "
                          "(the paper's) or 0.05")
    return float(alpha)


def _narrow_for_standing(space: ParameterSpace, table: pd.DataFrame, standing: pd.Series):
    """Halve the range of the factor whose level best separates standing from collapsed runs.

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
        raise AnalysisError(f"{int(standing.sum())} of {len(table)} screening runs stood (the column did "
                            "not collapse) at high and low levels alike: the material is too cohesive "
                            "for this fidelity; lower the surface-energy range or use a larger fidelity")
    lo, hi = (best.low, best.center) if score > 0 else (best.center, best.high)
    note = {"factor": best.code, "name": best.name, "from": [best.low, best.high], "to": [lo, hi],
            "standing_runs": int(standing.sum()), "association": score,
            "reason": f"{int(standing.sum())} runs stood; {score:+d} more of them at the "
                      f"{'high' if score > 0 else 'low'} level of {best.code}"}
    return space.with_range(best.code, lo, hi), note


@atomic_stage
def run_pb(config: Config, out_dir: Path, *, responses: Path | None = None, coded: bool = False,
           evaluator: Evaluator | None = None, alpha: float | None = None,
           standing_rounds: int = 2) -> PBSummary:
    """Plackett-Burman screening of all factors of the config (paper section 3.1).

    A replayed file in natural units is coded by its own two levels per factor (the
    summary's ``coding`` and ``factors`` say which); a coded file must stay within +-1.
    When simulating, a design in which too many columns stood is redone (at most
    ``standing_rounds`` times) with the range of the factor most associated with standing
    halved on that side; the narrowed ranges are in the summary and later stages use them.
    """
    out_dir = Path(out_dir)
    narrowed: list[dict[str, Any]] = []
    space = config.space
    alpha = check_alpha(config.campaign.significance_level if alpha is None else alpha)
    design_coded = plackett_burman(len(space))
    dropped_notes: list[str] = []
    if responses is not None:
        resp = read_responses(responses, space, coded=coded, coded_limit=1.0, own_levels=not coded)
        space = space.subset(list(resp.natural.columns))
        if resp.levels:
            for code, (lo, hi) in resp.levels.items():
                space = space.with_range(code, lo, hi)
            coding = f"natural units in {Path(responses).name}, coded by the file's own low and high levels"
        else:
            coding = f"coded levels in {Path(responses).name} (natural units from the config's ranges)"
        table = replay_table(space, resp.natural, resp.coded, resp.angle)
        dropped_notes = [f"{d}: empty angle" for d in resp.dropped]
        design = table.drop(columns=["angle", "status"])
    else:
        if evaluator is None:
            raise AnalysisError("run-pb needs either --responses or a simulator")
        coding = "the config's ranges (simulated)"
        for round_ in range(standing_rounds + 1):
            design = design_frame(space, design_coded)
            write_csv(out_dir / "design.csv", design)
            label = "PB" if round_ == 0 else f"PB (narrowed {round_})"
            results = simulate_design(config, space, space.to_natural(design_coded), evaluator, label)
            table = results_table(design, results)
            n_ok = int(table["angle"].notna().sum())
            standing = table["status"] == RunStatus.STANDING
            if n_ok >= len(space) + 2 or not standing.any() or round_ == standing_rounds:
                break
            space, note = _narrow_for_standing(space, table, standing)
            narrowed.append(note)
            write_csv(out_dir / f"results_round{round_ + 1}.csv", table)
    write_csv(out_dir / "design.csv", design)
    write_csv(out_dir / "results.csv", table)
    good, dropped = usable(table, len(space) + 2, "Plackett-Burman")
    coded_cols = good[[f"{c}_coded" for c in space.codes]].copy()
    coded_cols.columns = space.codes
    res = pb_anova(coded_cols, good["angle"].to_numpy(), alpha)
    write_csv(out_dir / "anova.csv", res.anova)
    pvals = res.anova.set_index("source")["p"]
    pareto_chart(res.effects, pvals, alpha, out_dir / "pareto.png",
                 {f.code: f.name for f in space.factors})
    summary = PBSummary(
        source=str(responses) if responses else "simulated", coding=coding,
        factors={f.code: {"name": f.name, "low": f.low, "high": f.high} for f in space.factors},
        n_runs=int(len(table)), n_used=int(len(good)),
        n_standing=int((table["status"] == RunStatus.STANDING).sum()), alpha=alpha,
        effects=res.effects.to_dict(), coefficients_coded=res.coefficients.to_dict(),
        p_values={c: float(pvals[c]) for c in space.codes}, ranking=res.ranking,
        significant=res.significant, r2=res.r2, adj_r2=res.adj_r2,
        model=res.anova.iloc[0][["sum_sq", "df", "mean_sq", "F", "p"]].to_dict(),
        dropped=dropped + dropped_notes, narrowed=narrowed)
    summary.write(out_dir)
    return summary


def screened_space(config: Config, pb: PBSummary) -> ParameterSpace:
    """The config's space with the (possibly narrowed, or replayed) ranges PB screened."""
    space = config.space
    for code, f in pb.factors.items():
        g = space.factor(code)
        if (f["low"], f["high"]) != (g.low, g.high):
            space = space.with_range(code, f["low"], f["high"])
    return space
