"""PSO, the PSO-BP network, the surrogate comparison and the pso-bp/predict commands."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from strawcal_cli.main import main

from strawcal.errors import AnalysisError
from strawcal.stages.psobp import run_pso_bp
from strawcal.surrogate.bpnn import BPSettings, load_bp, train_pso_bp
from strawcal.surrogate.compare import stratified_split
from strawcal.surrogate.pso import PSOSettings, pso_minimize

ROOT = Path(__file__).resolve().parents[1]


def test_pso_minimises_the_sphere_function():
    res = pso_minimize(lambda X: ((X - 0.3) ** 2).sum(axis=1), -np.ones(5), np.ones(5),
                       PSOSettings(n_particles=40, iterations=150), rng=1)
    assert np.allclose(res.x, 0.3, atol=1e-3) and res.fun < 1e-5
    assert np.all(np.diff(res.history) <= 0)


def test_pso_minimises_rosenbrock():
    def rosen(X):
        return ((1 - X[:, :-1]) ** 2 + 100 * (X[:, 1:] - X[:, :-1] ** 2) ** 2).sum(axis=1)
    res = pso_minimize(rosen, -2 * np.ones(2), 2 * np.ones(2),
                       PSOSettings(n_particles=50, iterations=300, vmax=0.1), rng=0)
    assert np.allclose(res.x, [1, 1], atol=0.05) and res.fun < 1e-3


def test_network_learns_an_analytic_response():
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 1, (60, 2))
    y = 40 + 3 * x[:, 0] - 2 * x[:, 1] ** 2
    split = {"train": np.arange(0, 48), "validation": np.arange(48, 54), "test": np.arange(54, 60)}
    m = train_pso_bp(x, y, ["a", "b"], split, BPSettings(), seed=2)
    err = m.predict(x[54:]) - y[54:]
    assert np.sqrt(np.mean(err**2)) < 0.15


def test_stratified_split_is_17_3_3_by_point_type(paper):
    kinds = list(pd.read_csv(paper / "table10_ccd.csv")["point_type"])
    s = stratified_split(kinds, 3, 3, seed=4)
    assert [len(s[k]) for k in ("train", "validation", "test")] == [17, 3, 3]
    for k in ("validation", "test"):
        assert sorted(kinds[i] for i in s[k]) == ["axial", "centre", "factorial"]


def test_paper_ccd_replay(config, paper, tmp_path):
    s = run_pso_bp(config, tmp_path, responses=paper / "table10_ccd.csv", factors=["C", "E", "G"])
    for k in ("train", "validation", "test", "all"):
        assert set(s.metrics[k]) >= {"r", "mse"}
    assert s.metrics["all"]["r"] > 0.95
    cv = s.cross_validation
    assert set(cv) == {"rsm", "pso_bp", "gp"} and all("loo_rmse" in v for v in cv.values())
    # the quadratic's LOO RMSE equals sqrt(PRESS/n) of the CCD fit (pred R2 0.9295)
    assert cv["rsm"]["loo_q2"] == pytest.approx(0.9295, abs=0.0001)
    rec = s.recommended_model
    best = min(cv, key=lambda m: cv[m]["loss"])  # the one-SE rule: within one SE of the best
    assert cv[rec]["loss"] <= cv[best]["loss"] + cv[best]["loss_se"]
    assert "one-standard-error" in s.recommendation_rule
    opt = s.optimum
    assert opt.model == rec
    assert abs(opt.details["predicted_by_models"][rec] - 42.3) < 0.1
    assert set(opt.parameters) == {"rolling_friction_straw_straw", "static_friction_straw_steel",
                                      "jkr_surface_energy"}
    for f in ("mse_epochs.png", "regression.png", "pso_fitness.png", "predicted_vs_actual.png", "model.pt"):
        assert (tmp_path / f).is_file()
    m = load_bp(tmp_path / "model.pt")
    p = s.optimum_pso_bp.parameters
    assert m.predict(np.array([[p[n] for n in m.names]]))[0] == pytest.approx(
        s.optimum_pso_bp.predicted_angle_deg, abs=1e-9)


def test_fixed_seed_reproduces_in_another_process(paper, tmp_path):
    code = ("from pathlib import Path; import json; from strawcal.config import load_config;"
            "from strawcal.stages.psobp import run_pso_bp;"
            f"s = run_pso_bp(load_config(), Path({str(tmp_path)!r}) / 'p', responses=Path({str(paper / 'table10_ccd.csv')!r}),"
            " factors=['C','E','G'], seed=11);"
            "print(json.dumps([s.metrics, s.optimum_pso_bp.parameters]))")
    a = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    w1 = load_bp(tmp_path / "p" / "model.pt").theta
    b = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    w2 = load_bp(tmp_path / "p" / "model.pt").theta
    assert a == b
    assert np.array_equal(w1, w2)


def test_bad_inputs(config, paper, tmp_path):
    d = pd.read_csv(paper / "table10_ccd.csv")
    few = tmp_path / "few.csv"
    d.head(12).to_csv(few, index=False)
    with pytest.raises(AnalysisError, match="too few"):
        run_pso_bp(config, tmp_path / "a", responses=few, factors=["C", "E", "G"])
    const = tmp_path / "const.csv"
    d.assign(angle=40.0).to_csv(const, index=False)
    with pytest.raises(AnalysisError, match="constant"):
        run_pso_bp(config, tmp_path / "b", responses=const, factors=["C", "E", "G"])
    with pytest.raises(AnalysisError, match=r"outside the angles the data cover \(39.58-43.80 deg\); "
                                            r"the nearest reachable angle is 43.80"):
        run_pso_bp(config, tmp_path / "c", responses=paper / "table10_ccd.csv", factors=["C", "E", "G"],
                   target=50)
    nan = tmp_path / "nan.csv"
    d.assign(angle=d["angle"].where(d.index != 3)).to_csv(nan, index=False)
    s = run_pso_bp(config, tmp_path / "d", responses=nan, factors=["C", "E", "G"])
    assert s.n_runs == 22 and s.dropped == ["line 5: empty angle"]


def test_cli_pso_bp_and_predict(paper, tmp_path):
    r = CliRunner().invoke(main, ["pso-bp", "--responses", str(paper / "table10_ccd.csv"),
                                  "--factors", "C,E,G", "--out", str(tmp_path / "p")])
    assert r.exit_code == 0, r.output
    assert "recommended" in r.output
    summary = json.loads((tmp_path / "p" / "summary.json").read_text())
    assert summary["recommended_model"] in ("rsm", "pso_bp", "gp")
    r = CliRunner().invoke(main, ["predict", str(tmp_path / "p" / "model.pt"), "C=0.17", "E=0.45", "G=0.03"])
    assert r.exit_code == 0 and "deg" in r.output
    r = CliRunner().invoke(main, ["predict", str(tmp_path / "p" / "model.pt"), "C=0.17"])
    assert r.exit_code == 2 and "give a value for" in r.output
    r = CliRunner().invoke(main, ["pso-bp", "--responses", str(paper / "table10_ccd.csv"),
                                  "--factors", "C,E,G", "--target", "80", "--out", str(tmp_path / "x")])
    assert r.exit_code == 5 and "nearest reachable angle" in r.output


def test_a_ccd_that_lost_runs_compares_the_quadratic_and_the_gp_without_the_network(config, paper, tmp_path):
    """A campaign's CCD with 8 of its 23 runs partly standing leaves 15 heaps, too few for
    PSO-BP's train/validation/test split: the stage says so and recommends between the two
    models it can fit, instead of failing the chain."""
    from strawcal.stages.artifacts import SurrogateSummary

    d = pd.read_csv(paper / "table10_ccd.csv").rename(columns={"Cc": "C_coded", "Ec": "E_coded",
                                                               "Gc": "G_coded"})
    d["partly_standing"] = d.index.isin(d.index[d["point_type"] == "factorial"])
    (tmp_path / "ccd").mkdir()
    d.to_csv(tmp_path / "ccd" / "results.csv", index=False)
    s = run_pso_bp(config, tmp_path / "p", ccd_dir=tmp_path / "ccd")
    assert s.n_runs == 15 and len(s.dropped) == 8 and "PSO-BP not trained" in s.network_note
    assert set(s.cross_validation) == {"rsm", "gp"} and s.recommended_model in ("rsm", "gp")
    assert s.optimum_pso_bp is None and s.model_file is None and not (tmp_path / "p" / "model.pt").exists()
    assert SurrogateSummary.read(tmp_path / "p") == s
    with pytest.raises(AnalysisError, match="15 runs are too few"):  # a file given for the network
        run_pso_bp(config, tmp_path / "q", responses=tmp_path / "ccd" / "results.csv")
