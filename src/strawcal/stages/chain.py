"""The whole classic calibration chain.

PB -> steepest ascent -> CCD (quadratic RSM, optimum) -> surrogates -> verification
simulations at the optimum with fresh seeds -> report. Every stage writes its files into
``runs/<campaign>/<stage>/`` and reads the previous stage's summary, so a stopped campaign
resumes from the run store without redoing finished runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..campaign import Evaluator
from ..config import Config
from ..errors import AnalysisError, StrawcalError
from ..report import write_report
from .artifacts import CCDSummary, PBSummary, SteepestSummary, SurrogateSummary, VerifySummary
from .ccd import run_ccd
from .pb import run_pb
from .psobp import run_pso_bp
from .steepest import run_steepest
from .verify import run_verify


@dataclass(frozen=True)
class ChainResult:
    pb: PBSummary
    steepest: SteepestSummary
    ccd: CCDSummary | None
    surrogates: SurrogateSummary | None
    verify: VerifySummary | None
    report: Path


def run_campaign(config: Config, campaign_dir: Path, evaluator: Evaluator,
                 log=lambda msg: None, replicates: int | str | None = None) -> ChainResult:
    """PB -> steepest -> CCD -> surrogates -> verify -> report, each stage into its folder.

    ``replicates`` (N or "auto") replicates PB and the CCD (auto: sized by their own pilots)
    and runs every steepest-ascent step as many times as PB's design was replicated."""
    d = Path(campaign_dir)
    log("stage 1/6: Plackett-Burman screening")
    pb = run_pb(config, d / "pb", evaluator=evaluator, replicates=replicates)
    if pb.replication.get("replicates", 1) > 1:
        log(f"  {pb.replication['replicates']} replicates ({pb.replication['mode']}), "
            f"{pb.replication['simulations']} simulations")
    for n in pb.narrowed:
        log(f"  {n['reason']}: {n['factor']} narrowed from {n['from'][0]:.6g}-{n['from'][1]:.6g} to "
            f"{n['to'][0]:.6g}-{n['to'][1]:.6g} and screened again")
    log(f"  significant: {', '.join(pb.significant) or 'none'}")
    log("stage 2/6: steepest ascent")
    st = run_steepest(config, d / "steepest", pb_dir=d / "pb", evaluator=evaluator,
                      replicates=pb.replication.get("replicates", 1))
    log(f"  factors: {', '.join(st.factors)} ({st.factor_choice})")
    log(f"  best step {st.best_step}: {st.best_angle_deg:.2f} deg")
    log("stage 3/6: central composite design")
    ccd = surrogate = verify = None
    try:
        ccd = run_ccd(config, d / "ccd", steepest_dir=d / "steepest", evaluator=evaluator,
                      replicates=replicates)
        log(f"  R2 {ccd.r2:.3f}, pred R2 {ccd.pred_r2_text(3)}")
    except AnalysisError as exc:
        log(f"  CCD analysis failed: {exc}")
    if ccd:
        log("stage 4/6: surrogates (RSM, PSO-BP, GP) by cross-validation")
        try:
            surrogate = run_pso_bp(config, d / "pso-bp", ccd_dir=d / "ccd")
            log("  LOO RMSE " + ", ".join(f"{k} {v['loo_rmse']:.3f}"
                                          for k, v in surrogate.cross_validation.items())
                + f"; recommended {surrogate.recommended_model}")
        except StrawcalError as exc:
            log(f"  surrogate stage skipped: {exc}")
    source = d / "pso-bp" if surrogate else d / "ccd"
    if surrogate or (ccd and ccd.optimum.reachable):
        log(f"stage 5/6: verification at the optimum of {source.name}")
        verify = run_verify(config, d / "verify", ccd_dir=source, evaluator=evaluator)
        if verify.equivalence:
            from ..verdict import Verdict
            log(f"  {Verdict.from_json(verify.equivalence).sentence()}")
    elif ccd:
        log(f"  {ccd.optimum.message}")
    log("stage 6/6: report")
    report = write_report(config, d)
    log(f"  {report}")
    return ChainResult(pb, st, ccd, surrogate, verify, report)
