"""Multi-fidelity calibration on a two-fidelity stand-in with a known high-fidelity answer."""

import json

import numpy as np
import pytest
from click.testing import CliRunner
from strawcal_cli.main import main

from strawcal.campaign import Evaluator
from strawcal.config import load_config
from strawcal.stages.artifacts import out_of_range_sentence
from strawcal.stages.mfbo import EDGE_RADIUS, CoKriging, mfbo_evaluators, run_mfbo
from strawcal.verdict import best_attempt, sequential_alpha

MF = "python:tests.backends:two_fidelity"


def test_cokriging_recovers_rho_and_the_high_fidelity_surface():
    rng = np.random.default_rng(0)
    xl = rng.uniform(-1, 1, (30, 1))
    xh = rng.uniform(-1, 1, (8, 1))

    def high(x):
        return 40 + 5 * x[:, 0]

    def low(x):
        return 0.8 * high(x) + 2
    m = CoKriging(xl, low(xl) + rng.normal(0, 0.2, 30), xh, high(xh) + rng.normal(0, 0.2, 8))
    assert m.rho == pytest.approx(1.25, abs=0.2)
    grid = np.linspace(-1, 1, 21)[:, None]
    mu = m.predict(grid)[0]
    assert np.max(np.abs(mu - high(grid))) < 0.6


def test_mfbo_calibrates_to_the_known_answer_and_verifies_at_the_high_fidelity_only(config, tmp_path):
    evs = {f: Evaluator(config, tmp_path / "c", fidelity=f, backend=MF, jobs=2) for f in ("quick", "standard")}
    s = run_mfbo(config, tmp_path / "c" / "mfbo", evs, factors=["C", "G"],
                 costs={"quick": 1.0, "standard": 20.0}, budget=2000, ci_half_width_deg=2.0)
    assert s.success and s.cost_used <= 2000
    v = s.verification
    assert v["fidelity"] == "standard" and v["verdict"] in ("verified", "consistent")
    assert v == best_attempt(s.attempts, 42.3, 2.0)
    # the j-th set's equivalence at 5 %/(j (j + 1)): a false "verified" over all sets stays under 5 %
    assert [a["equivalence"]["tost_alpha"] for a in s.attempts] == [
        sequential_alpha(j) for j in range(1, len(s.attempts) + 1)]
    assert v["ci95_half_width_deg"] <= 2.0 and v["ci95_deg"][0] <= 42.3 + 2 * 2.0
    p = s.parameters
    # the target line at the high fidelity: G = 0.0715 - 0.1 (C - 0.14)
    assert p["jkr_surface_energy"] == pytest.approx(0.0715 - 0.1 * (p["rolling_friction_straw_straw"] - 0.14),
                                                    abs=0.012)
    import pandas as pd
    h = pd.read_csv(tmp_path / "c" / "mfbo" / "history.csv")
    assert set(h.loc[h["kind"] == "verify", "fidelity"]) == {"standard"}
    assert h["seed"].is_unique  # every run a fresh seed, also when a batch spans both fidelities
    assert (h["fidelity"] == "quick").sum() >= 5 and s.per_fidelity["quick"]["cost"] == (h["fidelity"] == "quick").sum()
    iv = s.parameter_intervals["jkr_surface_energy"]
    assert iv["low"] <= p["jkr_surface_energy"] <= iv["high"]


def test_mfbo_stops_and_names_the_bound_when_the_target_lies_outside_the_range(tmp_path):
    # with G <= 0.03 the stand-in's standard angle is at most 30 + 200 * 0.02 + 20 * 0.075 = 35.5 deg
    cfg = load_config(overrides={"parameters.jkr_surface_energy.high": 0.03,
                                 "parameters.jkr_surface_energy.default": 0.02})
    evs = {f: Evaluator(cfg, tmp_path / "c", fidelity=f, backend=MF, jobs=2) for f in ("quick", "standard")}
    s = run_mfbo(cfg, tmp_path / "c" / "mfbo", evs, factors=["G"], costs={"quick": 1.0, "standard": 20.0},
                 budget=2000, ci_half_width_deg=2.0)
    o = s.out_of_range
    assert not s.success and o is not None and o["side"] == "above"
    assert o["bounds_to_widen"] == ["parameters.jkr_surface_energy.high"]
    assert o["parameters"]["jkr_surface_energy"] == pytest.approx(0.03, abs=0.006)  # the band's closest point
    assert o["bound95_deg"] < 42.3 - 0.423 and o["n_measured"] >= 2
    assert o["measured_mean_deg"] == pytest.approx(35.5, abs=5.0)
    import pandas as pd
    h = pd.read_csv(tmp_path / "c" / "mfbo" / "history.csv")
    edge = h[h["kind"] == "edge"]
    assert len(edge) >= 2 and set(edge["fidelity"]) == {"standard"}
    # the last edge batch measured the point it stopped at (within EDGE_RADIUS coded, 0.0015 J/m2 here)
    assert edge["G"].iloc[-1] == pytest.approx(o["parameters"]["jkr_surface_energy"], abs=EDGE_RADIUS * 0.01)
    assert s.cost_used < 500  # it stopped instead of spending the budget
    assert "lies above what standard reaches" in out_of_range_sentence(o, 42.3, "standard")


def test_mfbo_fits_heaps_only_so_partly_standing_lumps_do_not_fake_a_reachable_target(tmp_path):
    """Heaps at standard reach at most 35.5 deg with G <= 0.03 (as above); every third seed above
    G = 0.02 is a lump of 60 deg. Averaged in, the lumps would put 42.3 deg within reach;
    left out of the model (and of any verdict), the search stops as out of range."""
    cfg = load_config(overrides={"parameters.jkr_surface_energy.high": 0.03,
                                 "parameters.jkr_surface_energy.default": 0.02})
    backend = "python:tests.backends:two_fidelity_with_lumps"
    evs = {f: Evaluator(cfg, tmp_path / "c", fidelity=f, backend=backend, jobs=2) for f in ("quick", "standard")}
    s = run_mfbo(cfg, tmp_path / "c" / "mfbo", evs, factors=["G"], costs={"quick": 1.0, "standard": 20.0},
                 budget=2000, ci_half_width_deg=2.0)
    import pandas as pd
    h = pd.read_csv(tmp_path / "c" / "mfbo" / "history.csv")
    lumps = h[h["partly_standing"]]
    assert len(lumps) >= 1 and set(lumps["angle"]) == {60.0} and set(lumps["fidelity"]) == {"standard"}
    assert not s.success and s.out_of_range is not None and s.out_of_range["side"] == "above"
    assert s.out_of_range["measured_mean_deg"] < 38.0  # the heaps' mean, not the lumps'
    assert all(a["verdict"] != "verified" for a in s.attempts)
    assert s.verification == best_attempt(s.attempts, 42.3, 2.0)  # the best set, not the last


def test_mfbo_evaluators_keep_the_campaigns_settings_and_fill_each_run_its_own(tmp_path):
    ev = Evaluator(load_config(), tmp_path / "c", fidelity="tiny", jobs=3, retry_failed=True)
    assert ev.shared_packings  # the config's default
    evs = mfbo_evaluators(ev, ["quick", "standard"])
    assert list(evs) == ["quick", "standard"]
    for f, e in evs.items():
        assert (e.fidelity, e.shared_packings, e.jobs, e.retry_failed) == (f, False, 3, True)
        assert e.campaign_dir == ev.campaign_dir and e.backend == ev.backend and e.density is None


def test_calibrate_mfbo_cli(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(main, ["calibrate", "--method", "mfbo", "--fidelities", "quick,standard",
                                  "--costs", "quick=1,standard=20", "--budget", "2000", "--backend", MF,
                                  "--factors", "C,G", "--name", "m", "--quiet",
                                  "--set", "parameters.jkr_surface_energy.high=0.11"])
    assert r.exit_code in (0, 3), r.output
    s = json.loads((tmp_path / "runs/m/mfbo/summary.json").read_text())
    for key in ("verdict", "mean_angle_deg", "ci95_deg", "tolerance_deg", "n_ok"):
        assert key in s["verification"]
    assert "parameters" in s and (r.exit_code == 0) == s["success"]
    r = CliRunner().invoke(main, ["calibrate", "--method", "mfbo", "--backend", MF])
    assert r.exit_code == 2 and "needs --fidelities" in r.output
    r = CliRunner().invoke(main, ["calibrate", "--costs", "quick=1", "--backend", MF])
    assert r.exit_code == 2 and "applies to --method mfbo" in r.output
    r = CliRunner().invoke(main, ["report", "--name", "m"])
    assert r.exit_code == 0
    assert "Multi-fidelity calibration" in (tmp_path / "runs/m/report/report.md").read_text()
    out = ["--set", "parameters.jkr_surface_energy.high=0.03", "--set", "parameters.jkr_surface_energy.default=0.02"]
    r = CliRunner().invoke(main, ["calibrate", "--method", "mfbo", "--fidelities", "quick,standard",
                                  "--costs", "quick=1,standard=20", "--budget", "2000", "--backend", MF,
                                  "--factors", "G", "--name", "o", "--quiet", *out])
    assert r.exit_code == 3 and "Stopped: the target 42.3 deg lies above what standard reaches" in r.output
    assert "widen parameters.jkr_surface_energy.high" in r.output
    assert CliRunner().invoke(main, ["report", "--name", "o", *out]).exit_code == 0
    assert "lies above what standard reaches" in (tmp_path / "runs/o/report/report.md").read_text()
