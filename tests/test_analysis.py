"""Golden tests against the paper's tables, and analytic responses with known answers."""

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from strawcal_cli.main import main

from strawcal.analysis.models import fit_rsm, pb_anova
from strawcal.design.doe import central_composite, plackett_burman, steepest_ascent_path
from strawcal.errors import AnalysisError, InputError
from strawcal.stages.artifacts import CCDSummary
from strawcal.stages.ccd import run_ccd
from strawcal.stages.pb import run_pb
from strawcal.stages.steepest import run_steepest


def test_pb_replay_reproduces_table7(config, paper, tmp_path):
    s = run_pb(config, tmp_path, responses=paper / "table6_pb.csv", coded=True)
    a = pd.read_csv(tmp_path / "anova.csv").set_index("source")
    assert list(pd.read_csv(tmp_path / "anova.csv").columns) == ["source", "sum_sq", "df", "mean_sq", "F", "p"]
    # Table 7 as printed (its model mean square 34.64 is a typo for 34.46 = 241.21 / 7)
    assert a.loc["Model", "sum_sq"] == pytest.approx(241.21, abs=0.005)
    assert a.loc["Model", "mean_sq"] == pytest.approx(34.46, abs=0.005)
    assert a.loc["Model", "F"] == pytest.approx(6.52, abs=0.005)
    assert a.loc["Model", "p"] == pytest.approx(0.0446, abs=0.00005)
    printed = {"A": (1.44, 0.2716, 0.6298), "B": (0.2107, 0.0399, 0.8515), "C": (115.51, 21.86, 0.0095),
               "D": (0.7651, 0.1448, 0.7229), "E": (42.23, 7.99, 0.0475), "F": (0.5167, 0.0978, 0.7701),
               "G": (80.55, 15.25, 0.0175)}
    for code, (ss, f, p) in printed.items():
        assert a.loc[code, "sum_sq"] == pytest.approx(ss, abs=0.006)
        assert a.loc[code, "F"] == pytest.approx(f, abs=0.006)
        assert a.loc[code, "p"] == pytest.approx(p, abs=0.00006)
    assert s.significant == ["C", "G", "E"]  # the paper's ranking 1, 2, 3
    assert (tmp_path / "pareto.png").stat().st_size > 1000


def test_ccd_replay_reproduces_table11_and_section33(config, paper, tmp_path):
    s = run_ccd(config, tmp_path, responses=paper / "table10_ccd.csv", coded=True, factors=["C", "E", "G"])
    a = pd.read_csv(tmp_path / "anova.csv").set_index("source")
    printed = {"Model": (31.12, 9, 64.26), "C": (3.65, 1, 67.80), "E": (14.72, 1, 273.62),
               "G": (0.0156, 1, 0.2897), "CE": (0.5408, 1, 10.05), "CG": (3.84, 1, 71.30),
               "EG": (5.02, 1, 93.38), "C^2": (0.0075, 1, 0.1397), "E^2": (0.0822, 1, 1.53),
               "G^2": (3.25, 1, 60.33)}
    for src, (ss, df, f) in printed.items():
        assert a.loc[src, "sum_sq"] == pytest.approx(ss, abs=0.006)
        assert a.loc[src, "df"] == df
        assert a.loc[src, "F"] == pytest.approx(f, abs=0.006)
    assert a.loc["Residual", "sum_sq"] == pytest.approx(0.6995, abs=0.00006)
    assert a.loc["Lack of Fit", "sum_sq"] == pytest.approx(0.2139, abs=0.00006)
    assert a.loc["Lack of Fit", "F"] == pytest.approx(0.7048, abs=0.0001)
    assert a.loc["Lack of Fit", "p"] == pytest.approx(0.6360, abs=0.00006)
    assert a.loc["Pure Error", "sum_sq"] == pytest.approx(0.4856, abs=0.00006)
    assert a.loc["Cor Total", "sum_sq"] == pytest.approx(31.82, abs=0.006)
    assert a.loc["CE", "p"] == pytest.approx(0.0074, abs=0.00006)
    assert a.loc["G", "p"] == pytest.approx(0.5995, abs=0.00006)
    assert s.r2 == pytest.approx(0.9780, abs=0.00005)
    assert s.adj_r2 == pytest.approx(0.9628, abs=0.00005)
    assert s.pred_r2 == pytest.approx(0.9295, abs=0.00005)
    assert s.cv_percent == pytest.approx(0.555, abs=0.0005)
    assert s.adeq_precision == pytest.approx(27.3389, abs=0.00005)
    c = s.coefficients_coded
    # the regression formula of section 3.3
    for term, v in {"Intercept": 42.10, "C": 0.5169, "E": 1.04, "G": 0.0338, "CE": -0.26,
                    "CG": 0.6925, "EG": -0.7925, "C^2": 0.0218, "E^2": -0.0719, "G^2": -0.452}.items():
        assert c[term] == pytest.approx(v, abs=0.005 if abs(v) > 1 else 0.00051)
    opt = s.optimum
    assert opt.reachable and opt.predicted_angle_deg == pytest.approx(42.3, abs=0.01)
    lo, hi = opt.details["best"]["prediction_interval_95"]
    assert lo < 42.3 < hi
    for name in ("perturbation", "predicted_vs_actual", "surface_CE", "surface_CG", "surface_EG"):
        assert (tmp_path / f"{name}.png").is_file()


def test_steepest_replay_picks_step_2_and_the_papers_ccd_region(config, paper, tmp_path):
    s = run_steepest(config, tmp_path, factors=["C", "E", "G"], responses=paper / "table8_steepest_ascent.csv")
    assert s.best_step == 2
    assert s.best_relative_error_percent == pytest.approx(1.89, abs=0.005)
    reg = s.ccd_region
    # Table 9: +-1 at 0.155/0.185, 0.44/0.46, 0.02/0.04
    assert reg["C"]["center"] == pytest.approx(0.17) and reg["C"]["half_range"] == pytest.approx(0.015)
    assert reg["E"]["half_range"] == pytest.approx(0.01) and reg["G"]["half_range"] == pytest.approx(0.01)


def test_analytic_quadratic_is_recovered():
    rng = np.random.default_rng(3)
    X, kinds = central_composite(3, 6)
    truth = {"Intercept": 40.0, "x": 1.5, "y": -0.8, "z": 0.3, "xy": 0.4, "xz": -0.2, "yz": 0.1,
             "x^2": -0.5, "y^2": 0.25, "z^2": 0.0}
    def f(p):
        x, y, z = p.T
        return (40 + 1.5 * x - 0.8 * y + 0.3 * z + 0.4 * x * y - 0.2 * x * z + 0.1 * y * z
                - 0.5 * x**2 + 0.25 * y**2)
    Xr = np.vstack([X, X])
    yv = f(Xr) + rng.normal(0, 0.05, len(Xr))
    res = fit_rsm(pd.DataFrame(Xr, columns=["x", "y", "z"]), yv)
    for k, v in truth.items():
        assert res.coefficients_coded[k] == pytest.approx(v, abs=0.05)
    assert kinds.count("centre") == 6 and kinds.count("axial") == 6 and kinds.count("factorial") == 8


def test_pb_recovers_main_effects():
    D = plackett_burman(7)
    assert D.shape == (12, 7)
    assert np.allclose(D.T @ D, 12 * np.eye(7))  # orthogonal columns
    rng = np.random.default_rng(0)
    y = 40 + D @ np.array([0.1, 0, 3, 0, 1.5, 0, 2]) + rng.normal(0, 0.1, 12)
    res = pb_anova(pd.DataFrame(D, columns=list("ABCDEFG")), y, 0.1)
    assert res.ranking[:3] == ["C", "G", "E"]
    assert res.effects["C"] == pytest.approx(6.0, abs=0.2)
    assert set(res.significant) >= {"C", "G", "E"}


def test_steepest_path_modes():
    p = steepest_ascent_path(np.array([2.0, -1.0]), 3, "paper")
    assert p.tolist() == [[-1, 1], [0, 0], [1, -1]]
    g = steepest_ascent_path(np.array([2.0, -1.0]), 3, "gradient", step_coded=0.5)
    assert g[2].tolist() == [1.0, -0.5]


def test_bad_responses_files(config, paper, tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("A,B,angle\n1,1,40\n")
    with pytest.raises(InputError, match="lacks the column"):
        run_ccd(config, tmp_path / "o", responses=bad, factors=["C", "E", "G"])
    bad.write_text("C,E,G,angle\n0.1,0.4,x,40\n")
    with pytest.raises(InputError, match=r"column 'G' has non-numeric cells \(line 2\)"):
        run_ccd(config, tmp_path / "o", responses=bad, factors=["C", "E", "G"])
    few = tmp_path / "few.csv"
    pd.read_csv(paper / "table10_ccd.csv").head(8).to_csv(few, index=False)
    with pytest.raises(AnalysisError, match="needs at least 11 runs with an angle, but the data hold 8"):
        run_ccd(config, tmp_path / "o", responses=few, coded=True, factors=["C", "E", "G"])
    const = tmp_path / "const.csv"
    d = pd.read_csv(paper / "table6_pb.csv")
    d["angle"] = 40.0
    d.to_csv(const, index=False)
    with pytest.raises(AnalysisError, match="constant"):
        run_pb(config, tmp_path / "o", responses=const, coded=True)
    sing = tmp_path / "sing.csv"
    d = pd.read_csv(paper / "table6_pb.csv")
    d["B"] = d["A"]
    d.to_csv(sing, index=False)
    with pytest.raises(AnalysisError, match="singular"):
        run_pb(config, tmp_path / "o", responses=sing, coded=True)


def test_failed_runs_are_dropped_and_named(config, paper, tmp_path):
    d = pd.read_csv(paper / "table10_ccd.csv")
    d.loc[[2, 7], "angle"] = np.nan
    f = tmp_path / "nan.csv"
    d.to_csv(f, index=False)
    s = run_ccd(config, tmp_path / "o", responses=f, coded=True, factors=["C", "E", "G"])
    assert s.n_used == 21
    assert s.dropped == ["line 4: empty angle", "line 9: empty angle"]


def test_cli_replay_and_error_exit_codes(paper, tmp_path):
    r = CliRunner().invoke(main, ["run-pb", "--responses", str(paper / "table6_pb.csv"), "--coded",
                                  "--out", str(tmp_path / "pb")])
    assert r.exit_code == 0, r.output
    assert "significant at p < 0.1: C, G, E" in r.output
    r = CliRunner().invoke(main, ["ccd", "--responses", str(tmp_path / "missing.csv"), "--out",
                                  str(tmp_path / "ccd")])
    assert r.exit_code == 2 and "does not exist" in r.output
    # a folder that is not a stage's (here: holds pb/) is never replaced by a stage's outputs
    r = CliRunner().invoke(main, ["run-pb", "--responses", str(paper / "table6_pb.csv"), "--coded",
                                  "--out", str(tmp_path)])
    assert r.exit_code == 2 and "would be replaced" in r.output and (tmp_path / "pb").is_dir()
    # a failed replay leaves the previous complete outputs, not new results beside an old summary
    before = {p.name: p.read_bytes() for p in (tmp_path / "pb").iterdir()}
    short = tmp_path / "short.csv"
    short.write_text((paper / "table6_pb.csv").read_text().splitlines()[0] + "\n"
                     + "\n".join((paper / "table6_pb.csv").read_text().splitlines()[1:5]) + "\n")
    r = CliRunner().invoke(main, ["run-pb", "--responses", str(short), "--coded", "--out",
                                  str(tmp_path / "pb")])
    assert r.exit_code != 0 and "Traceback" not in r.output
    assert {p.name: p.read_bytes() for p in (tmp_path / "pb").iterdir()} == before


def test_ccd_region_is_shifted_to_keep_axial_points_physical(config):
    from strawcal.stages.ccd import feasible_region

    region, notes = feasible_region(config, {"G": {"center": 0.01, "half_range": 0.01},
                                             "C": {"center": 0.17, "half_range": 0.015}}, 1.68179)
    assert region["G"]["center"] - 1.68179 * region["G"]["half_range"] >= 0.0
    assert region["C"] == {"center": 0.17, "half_range": 0.015}
    assert len(notes) == 1 and notes[0].startswith("G: centre 0.01 ->")


def test_ccd_axial_points_stay_admissible_after_rounding_and_off_an_excluded_low(config):
    from strawcal.config import load_config
    from strawcal.design.doe import central_composite, rotatable_alpha
    from strawcal.space import ParameterSpace
    from strawcal.stages.ccd import feasible_region, region_space

    region, notes = feasible_region(config, {"A": {"center": 0.06, "half_range": 0.04}}, 1.68179)
    axial_low = region["A"]["center"] - 1.68179 * region["A"]["half_range"]
    assert axial_low > 0.05 and notes[0].startswith("A: centre 0.06 ->")
    ParameterSpace.validate_point(config.space, {"A": axial_low})  # LIGGGHTS takes it
    # G over its whole config range: the shifted axial point must not round to -3e-17
    embedded = load_config()  # G from 0.01 to 0.20: the shift landed at -2.8e-17 there
    whole = {f.code: {"center": f.center, "half_range": f.half_range}
             for f in embedded.space.subset(list("CEG")).factors}
    region, _ = feasible_region(embedded, whole, rotatable_alpha(3))
    coded, _ = central_composite(3, 1)
    for point in region_space(embedded, region).to_natural(coded):
        ParameterSpace.validate_point(embedded.space, dict(zip("CEG", point, strict=True)))


def test_ccd_warns_when_noise_dominates(config, paper, tmp_path):
    d = pd.read_csv(paper / "table10_ccd.csv")
    d["angle"] = 42 + np.random.default_rng(1).normal(0, 3, len(d))
    f = tmp_path / "noise.csv"
    d.to_csv(f, index=False)
    s = run_ccd(config, tmp_path / "o", responses=f, coded=True, factors=["C", "E", "G"])
    assert any("not significant" in w for w in s.warnings)
    good = run_ccd(config, tmp_path / "g", responses=paper / "table10_ccd.csv", coded=True,
                   factors=["C", "E", "G"])
    assert good.warnings == []


def test_a_run_with_leverage_one_leaves_the_predicted_r2_undefined(config, tmp_path):
    """A 2-factor CCD that lost three of its eight non-centre runs keeps five of them and the
    centre: six distinct points for six terms, so each of the five alone pins the fit. PRESS
    and the predicted R2 are then undefined (Design-Expert: "not defined"), not -inf."""
    m, kinds = central_composite(2, 5)
    d = pd.DataFrame({"run": np.arange(1, len(m) + 1), "Cc": m[:, 0], "Gc": m[:, 1],
                      "angle": 40 + 3 * m[:, 0] - 2 * m[:, 1]
                      + np.random.default_rng(0).normal(0, 1, len(m)), "point_type": kinds})
    d.loc[[0, 1, 2], "angle"] = np.nan
    f = tmp_path / "lost.csv"
    d.to_csv(f, index=False)
    s = run_ccd(config, tmp_path / "o", responses=f, coded=True, factors=["C", "G"])
    assert s.n_used == 10 and np.isnan(s.pred_r2) and s.pred_r2_text() == "undefined"
    assert any("undefined: run(s) 4, 5, 6, 7, 8 have leverage 1" in w for w in s.warnings)
    back = CCDSummary.read(tmp_path / "o")
    assert back.pred_r2 is None and back.pred_r2_text() == "undefined"
    r = CliRunner().invoke(main, ["ccd", "--responses", str(f), "--coded", "--factors", "C,G",
                                  "--out", str(tmp_path / "cli")])
    assert r.exit_code == 0 and "pred R2 undefined" in r.output, r.output


def test_steepest_follows_at_most_the_largest_significant_effects(config, paper, tmp_path):
    """Table 7 at p < 0.9 makes six factors significant: the path and its CCD follow the three
    largest (campaign.max_surface_factors), and the choice says which stay at their defaults."""
    import dataclasses

    from strawcal.stages.steepest import choose_factors

    pb = run_pb(config, tmp_path, responses=paper / "table6_pb.csv", coded=True, alpha=0.9)
    assert len(pb.significant) >= 4
    chosen, why = choose_factors(pb, None, config.campaign.max_surface_factors)
    assert chosen == pb.ranking[:3] == ["C", "G", "E"]
    assert f"{len(pb.significant)} factors were significant" in why and "stay at their defaults" in why
    assert choose_factors(dataclasses.replace(pb, significant=["C", "G"]), None)[0] == ["C", "G"]
    assert choose_factors(pb, None, 6)[0] == [c for c in pb.ranking if c in pb.significant][:6]
