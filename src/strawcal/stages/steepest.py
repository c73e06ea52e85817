"""Steepest ascent from the screening result (paper section 3.2, Table 8): the path, its
runs and the CCD region around the best step."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..campaign import Evaluator
from ..config import Config
from ..design.doe import steepest_ascent_path
from ..errors import AnalysisError, OptionError
from ..responses import read_responses
from ..verdict import lump_note
from .artifacts import PBSummary, SteepestSummary
from .common import atomic_stage, heap_mask, line_plot, write_contact_sheet, write_csv
from .pb import largest_significant, screened_space
from .replicates import parse_replicates
from .tables import design_frame, replay_table, simulate_design

MIN_SURFACE_FACTORS = 2  # a CCD needs at least two factors (strawcal.design.doe.central_composite)


def choose_factors(pb: PBSummary, factors: list[str] | None, most: int = 3) -> tuple[list[str], str]:
    """The factors to follow and why: ``factors`` if given, else PB's significant ones (the
    largest effects when fewer than a response surface needs, the ``most`` largest when more
    are significant)."""
    if factors:
        return factors, "named with --factors"
    if not pb.significant:
        chosen = pb.ranking[:3]
        return chosen, (f"no factor was significant at p < {pb.alpha}; following the three "
                        f"largest effects {', '.join(chosen)}")
    if len(pb.significant) < MIN_SURFACE_FACTORS:
        extra = [c for c in pb.ranking if c not in pb.significant]
        chosen = list(pb.significant) + extra[:MIN_SURFACE_FACTORS - len(pb.significant)]
        return chosen, (f"only {', '.join(pb.significant)} was significant at p < {pb.alpha}; a "
                        f"response surface needs {MIN_SURFACE_FACTORS} factors, so the next largest "
                        f"effect joins it: {', '.join(chosen)}")
    if len(pb.significant) > most:
        chosen = largest_significant(pb, most)
        rest = [c for c in pb.significant if c not in chosen]
        return chosen, (f"{len(pb.significant)} factors were significant at p < {pb.alpha}; the {most} "
                        f"largest effects {', '.join(chosen)} are followed (campaign.max_surface_factors; "
                        f"a CCD in {len(pb.significant)} factors takes {2 ** len(pb.significant)} "
                        f"factorial runs), {', '.join(rest)} stay at their defaults")
    return list(pb.significant), f"the PB stage's significant factors at p < {pb.alpha}"


@atomic_stage
def run_steepest(config: Config, out_dir: Path, *, pb_dir: Path | None = None,
                 factors: list[str] | None = None, responses: Path | None = None, coded: bool = False,
                 evaluator: Evaluator | None = None, mode: str = "paper",
                 n_steps: int | None = None, replicates: int | str | None = None) -> SteepestSummary:
    """Steepest ascent from the PB result (paper section 3.2, Table 8)."""
    out_dir = Path(out_dir)
    target = config.campaign.target_angle_deg
    n_steps = n_steps or config.campaign.steepest_steps
    if n_steps < 2:
        raise OptionError(f"--steps {n_steps}: a steepest-ascent path needs at least 2 steps")
    effects: dict[str, float] = {}
    choice = "named with --factors"
    full_space = config.space
    if pb_dir is not None and PBSummary.exists(pb_dir):
        pb = PBSummary.read(pb_dir)
        effects = {k: float(v) for k, v in pb.effects.items()}
        factors, choice = choose_factors(pb, factors, config.campaign.max_surface_factors)
        full_space = screened_space(config, pb)
    if not factors:
        raise AnalysisError("no factors to follow: run `strawcal run-pb` first (its significant "
                            "factors are followed) or name them with --factors (e.g. C,E,G)")
    space = full_space.subset(factors)
    n_rep = parse_replicates(config.campaign.replicates if replicates is None else replicates)
    if n_rep == "auto":
        raise OptionError("--replicates auto sizes a designed experiment (PB, CCD); give steepest "
                          "ascent a number of replicates per step")
    if responses is not None:
        resp = read_responses(responses, space, coded=coded)
        table = replay_table(space, resp.natural, resp.coded, resp.angle)
        table.insert(0, "step", np.arange(1, len(table) + 1))
        path_nat = resp.natural.to_numpy(float)
        dropped_rows = list(resp.dropped)
        if len(path_nat) < 2:
            raise AnalysisError(f"{responses} holds {len(path_nat)} step(s) with an angle; a path needs "
                                "at least 2")
        if n_rep != 1:
            raise OptionError("--replicates applies to a simulated path; a replayed file holds its runs")
    else:
        if evaluator is None:
            raise AnalysisError("steepest needs either --responses or a simulator")
        eff = np.array([effects.get(c, 1.0) for c in space.codes])
        coded_path = steepest_ascent_path(eff, n_steps, mode)
        design = design_frame(space, coded_path)
        design.insert(0, "step", np.arange(1, len(design) + 1))
        path_nat = space.to_natural(coded_path)
        write_csv(out_dir / "design.csv", design)
        table = simulate_design(config, space, design, path_nat, evaluator, "steepest ascent", n_rep)
        dropped_rows = []
    table["relative_error_percent"] = (table["angle"] - target).abs() / target * 100
    write_csv(out_dir / "results.csv", table)
    write_contact_sheet(out_dir, table.to_dict("records"), "Steepest ascent: the final piles")
    good = heap_mask(table)
    if not good.any():
        raise AnalysisError("no steepest-ascent run gave a heap (each failed, stood or partly stood); "
                            "see results.csv for the reasons")
    # each step's mean over its replicates (one run per step without replicates)
    per = table[good].groupby("step")["angle"].agg(["mean", "std", "count"]).reindex(
        range(1, len(path_nat) + 1))
    per["relative_error_percent"] = (per["mean"] - target).abs() / target * 100
    best = int(per["relative_error_percent"].idxmin()) - 1
    center = path_nat[best]
    spacing = np.abs(np.diff(path_nat, axis=0))
    half = 0.5 * spacing[min(best, len(spacing) - 1)]  # the paper: +-1 half-way to the neighbours
    for j, f in enumerate(space.factors):
        if half[j] <= 0:
            raise AnalysisError(f"factor {f.code} does not change along the path; drop it")
    line_plot(per.index, {"simulated angle" + (" (mean of replicates)" if n_rep > 1 else ""): per["mean"]},
              "step", "angle (deg)", "Steepest ascent", out_dir / "steepest.png", hline=target)
    steps = []
    for i, row in enumerate(path_nat):
        st = per.iloc[i]
        runs = table[table["step"] == i + 1]
        steps.append({**dict(zip(space.codes, map(float, row), strict=True)),
                      "angle": None if np.isnan(st["mean"]) else float(st["mean"]),
                      "angle_sd": None if np.isnan(st["std"]) else float(st["std"]),
                      "n": int(0 if np.isnan(st["count"]) else st["count"]),
                      "relative_error_percent": None if np.isnan(st["relative_error_percent"])
                      else float(st["relative_error_percent"]),
                      "status": "ok" if st["count"] == len(runs) else ", ".join(sorted(set(
                          runs["status"].astype(str).where(heap_mask(runs) | runs["angle"].isna(),
                                                           "partly standing"))))})
    summary = SteepestSummary(
        source=str(responses) if responses else "simulated", target_angle_deg=target,
        factors=space.codes, mode=mode, factor_choice=choice, best_step=best + 1,
        best_angle_deg=float(per["mean"].iloc[best]),
        best_relative_error_percent=float(per["relative_error_percent"].iloc[best]),
        at_path_end=best in (0, len(path_nat) - 1),
        ccd_region={c: {"center": float(center[j]), "half_range": float(half[j])}
                    for j, c in enumerate(space.codes)},
        steps=steps,
        dropped=dropped_rows + [f"step {int(r['step'])}: " + (
            lump_note(r["angle"]) if r["angle"] == r["angle"]
            else str(r["status"])) for _, r in table[~good].iterrows()],
        replicates=int(n_rep))
    summary.write(out_dir)
    return summary
