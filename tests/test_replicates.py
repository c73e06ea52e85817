"""Replicated, blocked designs on analytic stand-ins with known answers."""

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from strawcal.campaign import Evaluator
from strawcal.stages.ccd import run_ccd
from strawcal.stages.pb import run_pb
from strawcal.stages.replicates import effect_power
from strawcal.stages.steepest import run_steepest

BLOCKED = "python:tests.backends:blocked_g_trend"


def test_replicated_pb_has_blocks_pure_error_and_finds_the_true_effect(config, tmp_path):
    ev = Evaluator(config, tmp_path / "c", backend=BLOCKED, jobs=2)
    s = run_pb(config, tmp_path / "c" / "pb", evaluator=ev, replicates=3, center_points=2)
    t = pd.read_csv(tmp_path / "c" / "pb" / "results.csv")
    assert len(t) == 3 * 14 and sorted(t["block"].unique()) == [0, 1, 2]
    # a block shares its seed (one packing) but for the second centre run, and no two runs
    # of a point share a seed
    assert t[t["point_type"] == "factorial"].groupby("block")["seed"].nunique().tolist() == [1, 1, 1]
    assert t.groupby(["A", "B", "C", "D", "E", "F", "G"])["seed"].apply(lambda v: v.is_unique).all()
    a = pd.read_csv(tmp_path / "c" / "pb" / "anova.csv").set_index("source")
    assert a.loc["Block", "df"] == 2 and a.loc["Curvature", "df"] == 1
    # pure error: 13 distinct points (12 + the centre) over 42 runs, less 2 block df
    assert a.loc["Pure Error", "df"] == 42 - 13 - 2
    # the block term takes the shared 3 deg out of the pure error (the second centre run of a
    # block has a seed, so a block effect, of its own: the rest is about 1 deg of own noise)
    from strawcal.analysis.models import pure_error
    x = t[["A", "B", "C", "D", "E", "F", "G"]].to_numpy()
    ss, df = pure_error(x, t["angle"].to_numpy())
    assert math.sqrt(ss / df) > 2.5  # without the block term: sqrt(3^2 + 1^2) = 3.2
    assert math.sqrt(a.loc["Pure Error", "mean_sq"]) < 2.0
    assert s.significant == ["G"] and s.effects["G"] == pytest.approx(15.0, abs=1.0)
    assert s.curvature["p"] > 0.01  # the truth is linear
    rep = s.replication
    assert rep["replicates"] == 3 and rep["simulations"] == 42 and rep["blocks_in_anova"]


def test_auto_replicates_follow_the_power_calculation(config, tmp_path):
    from strawcal.config import load_config
    cfg = load_config(overrides={"parameters.jkr_surface_energy.high": 0.11, "campaign.smallest_effect_deg": 4.0})
    ev = Evaluator(cfg, tmp_path / "c", backend="python:tests.backends:noisy_g_trend", jobs=2)
    s = run_pb(cfg, tmp_path / "c" / "pb", evaluator=ev, replicates="auto")
    rep = s.replication
    sigma = rep["noise_sd_deg"]
    assert rep["mode"] == "auto" and rep["pilot_runs"] == 4 and sigma == pytest.approx(
        np.std(rep["pilot_angles_deg"], ddof=1))
    # by hand: 12 runs x N, effect SE = 2 sigma / sqrt(12 N), residual df 12 N - 8
    def power(n):
        df, se = 12 * n - 8, 2 * sigma / math.sqrt(12 * n)
        crit = stats.t.ppf(0.95, df)
        return stats.nct.sf(crit, df, 4.0 / se) + stats.nct.cdf(-crit, df, 4.0 / se)
    n = rep["replicates"]
    assert power(n) >= 0.8 and (n == 1 or power(n - 1) < 0.8) and rep["power"] == pytest.approx(power(n))
    assert rep["simulations"] == 12 * n + 4


def test_effect_power_matches_a_textbook_two_level_case():
    X = np.column_stack([np.ones(8), np.tile([-1.0, 1.0], 4)])
    # 8 runs, effect 2 sd: t-test of two groups of 4 with df 6
    p = effect_power(X, 1.0, 2.0, 0.05, 1)
    nc = 2.0 / (2 * 1.0 / math.sqrt(8))
    crit = stats.t.ppf(0.975, 6)
    assert p == pytest.approx(stats.nct.sf(crit, 6, nc) + stats.nct.cdf(-crit, 6, nc))


def test_replicated_steepest_and_ccd_average_and_block(config, tmp_path):
    ev = Evaluator(config, tmp_path / "c", backend=BLOCKED, jobs=2)
    st = run_steepest(config, tmp_path / "c" / "st", factors=["G", "C"], evaluator=ev, replicates=2)
    assert all(step["n"] == 2 for step in st.steps) and st.replicates == 2
    c = run_ccd(config, tmp_path / "c" / "ccd", factors=["G", "C"], evaluator=ev, replicates=2)
    a = pd.read_csv(tmp_path / "c" / "ccd" / "anova.csv").set_index("source")
    assert c.n_runs == 2 * (4 + 4 + config.campaign.ccd_center_points) and a.loc["Block", "df"] == 1
    # the true surface is linear in G with slope 150 deg per J/m2: its coded coefficient is
    # 150 x the half-range, the block effects (up to 4.8 deg) taken out by the block term
    assert c.coefficients_coded["G"] == pytest.approx(150.0 * c.region["G"]["half_range"], abs=1.0)
    # (the centre replicates of a block have seeds, so packings, of their own: their block
    # effects do not cancel, and the curvature terms carry that noise)
    assert abs(c.coefficients_coded["G^2"]) < 3.0 and c.std_dev < 4.0
    assert c.replication["blocks_in_fit"]
