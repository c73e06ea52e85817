"""Verification as an equivalence test, and a target with its own uncertainty."""

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from strawcal_cli.main import main

from strawcal.config import load_config
from strawcal.errors import AnalysisError
from strawcal.verdict import (
    Target,
    Verdict,
    equivalence_verdict,
    seeds_for_equivalence,
    sequential_alpha,
    verdict_of_runs,
)


def test_tost_verdicts_on_known_samples():
    rng = np.random.default_rng(0)
    on = 42.3 + rng.normal(0, 0.25, 12)
    v = equivalence_verdict(on, 42.3, 0.42)
    assert v.verdict == "verified" and -0.42 < v.tost_difference_deg[0] < v.tost_difference_deg[1] < 0.42
    wide = 42.3 + rng.normal(0, 5.0, 5)  # on target, but the interval is wider than the tolerance
    assert equivalence_verdict(wide, 42.3, 0.42).verdict == "consistent"
    off = 45.0 + rng.normal(0, 0.25, 12)
    assert equivalence_verdict(off, 42.3, 0.42).verdict == "rejected"
    # the 90 % CI is the TOST interval: a mean 0.3 off with a tight sd is verified at 0.42 ...
    near = 42.6 + rng.normal(0, 0.05, 10)
    assert equivalence_verdict(near, 42.3, 0.42).verdict == "verified"
    # ... but not when the target itself is uncertain: no calibration is more exact than it
    fuzzy = Target(42.3, sd_deg=1.0, n=5)
    v = equivalence_verdict(on, fuzzy, 0.42)
    assert v.verdict == "consistent" and v.target_ci95_deg[0] < 42.3 - 1.0
    assert seeds_for_equivalence(0.25, 0.42, fuzzy) == 100_000  # no number of seeds is enough
    assert seeds_for_equivalence(0.25, 2.0, fuzzy) < 10


def test_one_heap_reads_as_one_heap_not_as_a_spread_of_zero():
    one = equivalence_verdict([45.49], 42.3, 0.42).sentence()
    assert one.startswith("REJECTED: 45.49 deg from 1 seed, no interval from one seed; target 42.3 deg")
    assert "+- 0.00" not in one
    two = equivalence_verdict([41.0, 43.0], 42.3, 0.42).sentence()
    assert two.startswith("CONSISTENT: 42.00 +- 1.41 deg over 2 seeds, 95 % CI 29.29-54.71 deg;")


def test_verify_leads_with_the_verdict_and_exits_0_only_when_verified(tmp_path, monkeypatch, paper):
    monkeypatch.chdir(tmp_path)
    standin = "python:strawcal.standin:paper_response"
    r = CliRunner().invoke(main, ["ccd", "--responses", str(paper / "table10_ccd.csv"),
                                  "--factors", "C,E,G", "--out", "ccd", "--set",
                                  "parameters.jkr_surface_energy.high=0.11"])
    assert r.exit_code == 0, r.output
    base = ["verify", "--from", "ccd", "--backend", standin, "--name", "v", "--set",
            "parameters.jkr_surface_energy.high=0.11"]
    r = CliRunner().invoke(main, [*base, "--seeds", "8", "--out", "v8"])
    assert r.exit_code == 0 and any(line.startswith("VERIFIED: ") for line in r.output.splitlines()), r.output
    s = json.loads((tmp_path / "v8" / "summary.json").read_text())
    for key in ("verdict", "mean_angle_deg", "ci95_deg", "tolerance_deg", "n_ok", "parameters"):
        assert key in s
    assert s["verdict"] == "verified" and s["n_ok"] == 8 and s["tolerance_deg"] == pytest.approx(0.423)
    lo, hi = s["ci95_deg"]
    assert lo < s["mean_angle_deg"] < hi
    # each calibrated factor's interval: its ends are predicted (by the CCD's quadratic, along
    # its profile through the optimum) at the target +- the CI's half-width
    half = (hi - lo) / 2
    ccd = json.loads((tmp_path / "ccd" / "summary.json").read_text())
    profs = ccd["optimum"]["details"]["profiles"]
    assert set(s["parameter_intervals"]) == set(profs) == set(s["parameters"])
    for name, iv in s["parameter_intervals"].items():
        assert iv["low"] <= iv["value"] <= iv["high"]
        x, y = np.array(profs[name]["x"]), np.array(profs[name]["angle"])
        for end in ("low", "high"):
            j = int(np.argmin(np.abs(x - iv[end])))
            assert abs(y[j] - 42.3) <= half + 1e-9
        if not iv["clipped"]:  # one grid step further out is beyond the half-width
            j_lo, j_hi = int(np.argmin(np.abs(x - iv["low"]))), int(np.argmin(np.abs(x - iv["high"])))
            assert abs(y[j_lo - 1] - 42.3) > half or abs(y[j_hi + 1] - 42.3) > half
    assert "calibrated: " in r.output and "jkr_surface_energy = " in r.output
    r = CliRunner().invoke(main, [*base, "--seeds", "3", "--tolerance-percent", "0.1", "--out", "v3"])
    assert r.exit_code == 3 and any(line.split(":")[0] in ("CONSISTENT", "REJECTED")
                                    for line in r.output.splitlines()), r.output
    assert "seeds would verify a set that is on target" in r.output
    v3 = json.loads((tmp_path / "v3" / "summary.json").read_text())
    assert v3["verdict"] != "verified"
    # a rejected verification's values are a candidate, never "calibrated"
    assert ("candidate, not calibrated (rejected): " if v3["verdict"] == "rejected" else "calibrated: ") in r.output
    r = CliRunner().invoke(main, ["report", "--out", "."])
    assert r.exit_code == 0, r.output
    # --at verifies a set given by hand: the CCD's optimum typed in is the same runs (reused)
    # and the same verdict; factors it does not name stay at the config's defaults
    at = [a for k, v in ccd["optimum"]["parameters"].items() for a in ("--at", f"{k}={v!r}")]
    r = CliRunner().invoke(main, [*base[:1], *base[3:], *at, "--seeds", "8", "--out", "vat"])
    assert r.exit_code == 0 and "8 reused" in r.output, r.output
    vat = json.loads((tmp_path / "vat" / "summary.json").read_text())
    assert vat["mean_angle_deg"] == s["mean_angle_deg"] and vat["verdict"] == "verified"
    assert vat["source"].startswith("given: ") and vat["model"] == "given"
    defaults = load_config(None).space.defaults()
    assert vat["parameters"] == defaults | ccd["optimum"]["parameters"]


def _verify_paper_optimum(paper, backend):
    """The paper's CCD optimum (Table 10 replayed) verified over 12 seeds of a stand-in."""
    g = ["--set", "parameters.jkr_surface_energy.high=0.11"]
    r = CliRunner().invoke(main, ["ccd", "--responses", str(paper / "table10_ccd.csv"), "--factors", "C,E,G",
                                  "--out", "ccd", *g])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(main, ["verify", "--from", "ccd", "--backend", f"python:tests.backends:{backend}",
                                  "--name", "v", "--seeds", "12", "--out", "v", *g])
    return r, json.loads(Path("v/summary.json").read_text())


def test_a_verification_with_standing_columns_is_not_verified(tmp_path, monkeypatch, paper):
    """The angles of the columns that collapsed would verify; the two that stood make the set
    consistent at most, and the output says so."""
    monkeypatch.chdir(tmp_path)
    r, s = _verify_paper_optimum(paper, "standing_every_fourth_seed")
    angles = [run["angle_deg"] for run in s["runs"] if run["status"] == "ok"]
    assert len(angles) == s["n_ok"] == 9 and s["equivalence"]["n_standing"] == 3
    assert equivalence_verdict(angles, 42.3, s["tolerance_deg"]).verdict == "verified"
    assert s["verdict"] == "consistent" and r.exit_code == 3, r.output
    assert "3 of 12 columns stood (no heap, not in the mean)" in r.output
    # at least half standing: the typical test at this set is no heap
    half = equivalence_verdict(angles[:3], 42.3, s["tolerance_deg"], n_standing=3)
    assert half.verdict == "rejected" and "3 of 6 columns stood" in half.sentence()


def test_a_partly_standing_column_is_counted_not_averaged(tmp_path, monkeypatch, paper):
    """A lump with walls above 70 deg has an image angle, but it stays out of the mean and
    caps the verdict, as a standing column does; one steep flank alone does not."""
    monkeypatch.chdir(tmp_path)
    r, s = _verify_paper_optimum(paper, "partly_standing_every_third_seed")
    ok = [run for run in s["runs"] if run["status"] == "ok"]
    lumps = [run["angle_deg"] for run in ok if run["angle_deg"] == 54.25]
    heaps = [run["angle_deg"] for run in ok if run["angle_deg"] != 54.25]
    assert len(ok) == 12 and len(lumps) == 4 and s["n_ok"] == 8
    assert s["mean_angle_deg"] == pytest.approx(np.mean(heaps))
    assert s["equivalence"]["n_partly_standing"] == 4 and s["equivalence"]["partly_standing_deg"] == lumps
    assert equivalence_verdict(heaps, 42.3, s["tolerance_deg"]).verdict == "verified"
    assert s["verdict"] == "consistent" and r.exit_code == 3, r.output
    assert "4 of 12 columns partly stood (a wall beside a slope, not in the mean: 54.25" in r.output
    # with the lumps in the mean the set would be rejected outright; as many lumps as heaps: rejected
    assert equivalence_verdict(heaps + lumps, 42.3, s["tolerance_deg"]).verdict == "rejected"
    assert equivalence_verdict(heaps[:4], 42.3, s["tolerance_deg"], partly_standing_deg=lumps).verdict == "rejected"
    one_wall = {"status": "ok", "angle_deg": 45.0, "image": {"views": [{"left_deg": 20.0, "right_deg": 85.0}]}}
    assert verdict_of_runs([one_wall] * 3, 45.0, 0.5).n_partly_standing == 0


def _pile(path, slope_deg):
    img = np.full((150, 500), 230, np.uint8)
    t = np.tan(np.radians(slope_deg))
    for row in range(20, 130):
        half = int((row - 20) / t)
        img[row, 250 - half:250 + half] = 40
    cv2.imwrite(str(path), img)


def test_measure_several_photos_gives_the_target_with_its_interval(tmp_path):
    for i, a in enumerate((40.0, 42.0, 44.0)):
        _pile(tmp_path / f"rep{i}.png", a)
    photos = [str(tmp_path / f"rep{i}.png") for i in range(3)]
    r = CliRunner().invoke(main, ["measure", *photos, "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    angles = [m["angle_deg"] for m in out["images"]]
    assert len(angles) == 3 and angles == sorted(angles)
    t = out["target"]
    assert t["n"] == 3 and t["mean_deg"] == pytest.approx(np.mean(angles))
    assert t["sd_deg"] == pytest.approx(np.std(angles, ddof=1))
    assert t["ci95_deg"][0] < t["mean_deg"] < t["ci95_deg"][1]
    assert abs(t["mean_deg"] - 42.0) < 2.0
    (tmp_path / "ov").mkdir()
    r = CliRunner().invoke(main, ["measure", *photos, "--overlay", str(tmp_path / "ov")])
    assert r.exit_code == 0 and "target_sd_deg = " in r.output and "target_n = 3" in r.output
    assert len(list((tmp_path / "ov").glob("*_overlay.png"))) == 3
    r = CliRunner().invoke(main, ["measure", *photos, "--overlay", str(tmp_path / "one.png")])
    assert r.exit_code == 2 and "give an existing folder" in r.output


def test_target_sd_and_n_go_together():
    from strawcal.config import load_config
    from strawcal.errors import ConfigError
    with pytest.raises(ConfigError, match="go together"):
        load_config(overrides={"campaign.target_sd_deg": 1.0})
    with pytest.raises(ConfigError, match="go together"):
        load_config(overrides={"campaign.target_sd_deg": 1.0, "campaign.target_n": 1})
    c = load_config(overrides={"campaign.target_sd_deg": 1.2, "campaign.target_n": 5})
    assert c.target().ci95_deg()[0] == pytest.approx(42.3 - 2.776 * 1.2 / 5**0.5, abs=1e-3)


def test_stored_runs_counts_standing_columns_in_a_folder_of_simulate_outputs(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "stored_runs.py"
    point = {"jkr_surface_energy": 0.26}
    for seed, status, angle in ((1, "ok", 36.94), (2, "standing", None), (3, "ok", 51.15)):
        (tmp_path / f"seed{seed}").mkdir()
        (tmp_path / f"seed{seed}" / "result.json").write_text(json.dumps(
            {"fidelity": "standard", "parameters": point, "status": status, "angle_deg": angle, "seed": seed}))
    r = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "3 runs (ok 2, standing 1)" in r.stdout and "CONSISTENT: 44.05" in r.stdout
    assert "1 of 3 columns stood" in r.stdout
    # a run whose deck lifted the cylinder at another speed is a point of its own
    (tmp_path / "slow").mkdir()
    (tmp_path / "slow" / "result.json").write_text(json.dumps(
        {"fidelity": "standard", "parameters": point, "status": "ok", "angle_deg": 37.64, "seed": 1}))
    (tmp_path / "slow" / "in.repose").write_text("fix             lift all move/mesh mesh tube linear 0.0 0.0 0.06\n")
    r = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "3 runs (ok 2, standing 1)" in r.stdout, r.stdout
    assert "jkr_surface_energy=0.26, lifted at 0.06 m/s (not 0.6): 1 runs (ok 1)" in r.stdout
    assert "37.64 deg (n = 1)" in r.stdout
    # and so is a run whose deck uses another contact law than the config's
    (tmp_path / "off").mkdir()
    (tmp_path / "off" / "result.json").write_text(json.dumps(
        {"fidelity": "standard", "parameters": point, "status": "ok", "angle_deg": 33.44, "seed": 1}))
    (tmp_path / "off" / "in.repose").write_text(
        "pair_style      gran model hertz tangential history cohesion sjkr rolling_friction cdt "
        "tangential_reduce off\n")
    r = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert ("jkr_surface_energy=0.26, rolling_friction cdt (not epsd2), tangential_reduce off (not on): "
            "1 runs (ok 1)") in r.stdout, r.stdout
    assert "3 runs (ok 2, standing 1)" in r.stdout and "33.44 deg (n = 1)" in r.stdout
    # a run that recorded its inputs is compared by all of them: here a particle model and a
    # fidelity setting; its bulk-matched density is the fidelity's own, not a difference
    from strawcal.config import load_config
    from strawcal.deck import run_inputs

    bent = load_config(overrides={"particles.curvature_deg": 60.0, "fidelity.standard.sphere_spacing_ratio": 0.6,
                                  "material.straw.density_kg_m3": 118.34})
    for name, cfg, angle in (("bent", bent, 39.5), ("plain", load_config(), 35.5)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "result.json").write_text(json.dumps(
            {"fidelity": "standard", "parameters": point, "status": "ok", "angle_deg": angle, "seed": 1,
             "inputs": run_inputs(cfg, "standard")}))
    r = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert ("jkr_surface_energy=0.26, fidelity.sphere_spacing_ratio 0.6 (not 0.525), "
            "particles.curvature_deg 60.0 (not 0.0): 1 runs (ok 1)") in r.stdout, r.stdout
    assert "3 runs (ok 2, standing 1)" not in r.stdout and "4 runs (ok 3, standing 1)" in r.stdout
    # a record from before an option existed ran at its neutral default: no difference
    older = run_inputs(load_config(), "standard")
    del older["particles"]["curvature_deg"]
    (tmp_path / "older").mkdir()
    (tmp_path / "older" / "result.json").write_text(json.dumps(
        {"fidelity": "standard", "parameters": point, "status": "ok", "angle_deg": 34.5, "seed": 2, "inputs": older}))
    r = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert "5 runs (ok 4, standing 1)" in r.stdout and "unset" not in r.stdout, r.stdout
    # a run recorded ok before strawcal counted lost spheres, whose log shows a blow-up
    (tmp_path / "older" / "log.liggghts").write_text(
        "    Step    Atoms    vrms    top\n     100     2000   0.1   0.1\n     200      100   15.0   0.5\n")
    r = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert "5 runs (ok 3, standing 1, unstable 1)" in r.stdout, r.stdout
    assert f"recorded ok but blew up, counted unstable above: {tmp_path / 'older'}: 1900 of 2000 spheres" in r.stdout
    assert json.loads((tmp_path / "older" / "result.json").read_text())["status"] == "ok"  # the store is unchanged
    r = subprocess.run([sys.executable, str(script), str(tmp_path / "none")], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "no runs in" in r.stderr and "Traceback" not in r.stderr


def test_stored_runs_compares_a_probe_with_the_plain_runs_across_folders(tmp_path):
    """Two folders read as one store: the timestep probe's heaps against the plain runs',
    the shift of the mean with its Welch interval (checked against the formula)."""
    import subprocess
    import sys
    from pathlib import Path

    from scipy import stats

    from strawcal.config import load_config
    from strawcal.deck import run_inputs

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "stored_runs.py"
    plain = load_config(overrides={"material.straw.density_mode": "particle", "material.straw.density_kg_m3": 118.34})
    probe = load_config(overrides={"material.straw.density_mode": "particle", "material.straw.density_kg_m3": 118.34,
                                   "fidelity.standard.timestep_rayleigh_fraction": 0.25})
    sets = {"dt025": (probe, (40.0, 42.0, 44.0)), "dt015": (plain, (35.0, 36.0, 37.0))}
    for folder, (cfg, angles) in sets.items():
        for seed, angle in enumerate(angles, 1):
            (tmp_path / folder / f"seed{seed}").mkdir(parents=True)
            (tmp_path / folder / f"seed{seed}" / "result.json").write_text(json.dumps(
                {"fidelity": "standard", "parameters": {}, "status": "ok", "angle_deg": angle, "seed": seed,
                 "inputs": run_inputs(cfg, "standard")}))
    r = subprocess.run([sys.executable, str(script), str(tmp_path / "dt025"), str(tmp_path / "dt015")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "standard at the defaults, heaps against those with the fewest differences from the config " \
           "(n = 3, 36.00 deg):" in r.stdout, r.stdout
    va, vb = 4.0 / 3, 1.0 / 3  # the variances of the means
    df = (va + vb) ** 2 / (va ** 2 / 2 + vb ** 2 / 2)
    half = stats.t.ppf(0.975, df) * (va + vb) ** 0.5
    assert (f"  fidelity.timestep_rayleigh_fraction 0.25 (not 0.15): +6.00 deg (n = 3, "
            f"Welch 95 % CI {6 - half:+.2f} to {6 + half:+.2f} deg)") in r.stdout, r.stdout
    # one folder alone has nothing to compare with; a folder without runs is named
    r = subprocess.run([sys.executable, str(script), str(tmp_path / "dt025")], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0 and "Welch" not in r.stdout, r.stdout
    r = subprocess.run([sys.executable, str(script), str(tmp_path / "dt025"), str(tmp_path / "none")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and f"no runs in {tmp_path / 'none'}" in r.stderr


def test_stored_runs_says_how_much_one_photo_of_a_heap_scatters(tmp_path):
    """The sd of a view's mean flank and of one flank over all views of a point's heaps (a
    partly standing lump left out), checked against statistics.stdev."""
    import statistics
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "stored_runs.py"
    piles = {1: [(30.0, 34.0), (36.0, 40.0)], 2: [(28.0, 30.0), (44.0, 38.0)], 3: [(80.0, 20.0), (85.0, 25.0)]}
    for seed, views in piles.items():
        (tmp_path / f"seed{seed}").mkdir()
        image = {"views": [{"left_deg": a, "right_deg": b} for a, b in views]}
        (tmp_path / f"seed{seed}" / "result.json").write_text(json.dumps(
            {"fidelity": "standard", "parameters": {}, "status": "ok", "seed": seed, "image": image,
             "angle_deg": statistics.fmean(x for v in views for x in v)}))
    r = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    heaps = [piles[1], piles[2]]  # seed 3 has two flanks above 70 deg: a lump
    photos = [(a + b) / 2 for views in heaps for a, b in views]
    flanks = [x for views in heaps for v in views for x in v]
    assert (f"one photo of one heap (a view's two flanks): sd {statistics.stdev(photos):.2f} deg over 4 views "
            f"of 2 heaps; one flank: sd {statistics.stdev(flanks):.2f} deg") in r.stdout, r.stdout


def test_a_search_of_several_sets_claims_a_false_verified_at_most_five_percent_of_the_time():
    """Five sets in a row at a true mean on the tolerance's edge (the hardest false case),
    stopping at the first verified: at 5 % a set the search claims a false "verified" about
    a fifth of the time; at the falling levels of sequential_alpha at most 5 %."""
    rng = np.random.default_rng(20261225)
    tol, n, sd, trials = 0.42, 12, 0.3, 2000
    sets = 42.3 + tol + rng.normal(0.0, sd, (trials, 5, n))  # every candidate is just off target

    def false_claims(level):
        return np.mean([any(equivalence_verdict(s, 42.3, tol, alpha=level(j)).verdict == "verified"
                            for j, s in enumerate(trial, start=1)) for trial in sets])

    fixed, spent = false_claims(lambda j: 0.05), false_claims(sequential_alpha)
    assert fixed > 0.15  # 1 - 0.95^5 = 0.23 at the edge: the inflation the levels exist for
    assert spent <= 0.05 + 3 * math.sqrt(0.05 * 0.95 / trials)  # within Monte Carlo error of 5 %
    assert equivalence_verdict(sets[0, 0], 42.3, tol, alpha=0.0125).tost_alpha == 0.0125
    with pytest.raises(AnalysisError, match="must lie in"):
        equivalence_verdict(sets[0, 0], 42.3, tol, alpha=0.1)


def test_a_summary_written_before_the_levels_loads_with_its_5_percent_interval():
    """Summaries from before 2026-12-25 name the TOST interval ci90_difference_deg and have no
    tost_alpha: the report must still read them, as tests at 5 %."""
    v = equivalence_verdict([42.1, 42.5, 42.2, 42.4, 42.3], 42.3, 0.5)
    old = {("ci90_difference_deg" if k == "tost_difference_deg" else k): x
           for k, x in v.to_json().items() if k != "tost_alpha"}
    back = Verdict.from_json(old)
    assert back == v and back.tost_alpha == 0.05 and "equivalence tested at" not in back.sentence()
    later = equivalence_verdict([42.1, 42.5, 42.2, 42.4, 42.3], 42.3, 0.5, alpha=sequential_alpha(2))
    assert Verdict.from_json(later.to_json()) == later
    assert later.sentence().endswith("; equivalence tested at 0.833 % (set 2 of a search, 5 %/(2 x 3))")
