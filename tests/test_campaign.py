"""Run store, resume, lock, failures as data, executors (Python-callable backend)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner
from strawcal_cli.main import main

from strawcal.campaign import CampaignLock, Evaluator
from strawcal.errors import CampaignLockedError
from strawcal.stages.pb import run_pb
from tests.backends import calls

ROOT = Path(__file__).resolve().parents[1]


def test_rerun_reuses_finished_runs(config, tmp_path, monkeypatch):
    log = tmp_path / "calls.txt"
    monkeypatch.setenv("STRAWCAL_TEST_CALLS", str(log))
    ev = Evaluator(config, tmp_path / "c", backend="python:tests.backends:counting", jobs=2)
    s1 = run_pb(config, tmp_path / "c" / "pb", evaluator=ev)
    assert len(calls(log)) == 12
    s2 = run_pb(config, tmp_path / "c" / "pb", evaluator=ev)
    assert len(calls(log)) == 12  # nothing run twice
    assert s1.effects == s2.effects


def test_failures_are_recorded_and_dropped(config, tmp_path):
    ev = Evaluator(config, tmp_path / "c", backend="python:tests.backends:flaky", jobs=2)
    with pytest.raises(Exception, match="only 6 of 12"):
        run_pb(config, tmp_path / "c" / "pb", evaluator=ev)
    results = [json.loads(p.read_text()) for p in (tmp_path / "c" / "runs").glob("*/result.json")]
    failed = [r for r in results if r["status"] == "failed"]
    assert len(failed) == 6 and all("simulated crash" in r["reason"] for r in failed)
    # the failed stage's runs and reasons are in pb.failed/; pb/ itself was not half-written
    assert (tmp_path / "c" / "pb.failed" / "results.csv").read_text().count("simulated crash") == 6
    assert not (tmp_path / "c" / "pb").exists()


def test_lock_refuses_a_second_process(tmp_path):
    with CampaignLock(tmp_path):
        code = ("from strawcal.campaign import CampaignLock; import sys\n"
                f"CampaignLock(__import__('pathlib').Path({str(tmp_path)!r})).__enter__()")
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert r.returncode != 0 and "is in use by pid" in r.stderr
    with CampaignLock(tmp_path):
        pass
    with CampaignLock(tmp_path), pytest.raises(CampaignLockedError):
        # flock is per open file: a second open in the same process conflicts too
        CampaignLock(tmp_path).__enter__()


def sigkill_after_calls(argv, cwd, env, log, n, timeout_s=120):
    """Start a campaign command in its own session and SIGKILL the whole group once ``log``
    has ``n`` lines (calls of the backend)."""
    p = subprocess.Popen(argv, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         start_new_session=True)
    deadline = time.time() + timeout_s
    while len(calls(log)) < n and time.time() < deadline:
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGKILL)
    p.wait()


def test_sigkill_midway_then_resume_loses_and_repeats_nothing(tmp_path):
    log = tmp_path / "calls.txt"
    env = {**os.environ, "STRAWCAL_TEST_CALLS": str(log), "STRAWCAL_TEST_SLEEP": "0.4",
           "PYTHONPATH": str(ROOT)}
    argv = [sys.executable, "-m", "strawcal_cli.main", "run-pb", "--backend",
            "python:tests.backends:counting", "--jobs", "1", "--name", "k", "--quiet"]
    sigkill_after_calls(argv, tmp_path, env, log, 5)
    done_before = {json.loads(f.read_text())["run_id"] for f in (tmp_path / "runs/k/runs").glob("*/result.json")}
    assert 3 <= len(done_before) < 12
    n_calls_before = len(calls(log))
    env["STRAWCAL_TEST_SLEEP"] = "0"
    r = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    runs = list((tmp_path / "runs/k/runs").glob("*/result.json"))
    assert len(runs) == 12
    # the resumed process ran only the missing runs (at most the one killed mid-way extra)
    assert len(calls(log)) - n_calls_before == 12 - len(done_before)
    assert "reused" in r.stderr


def test_dask_local_cluster_runs_a_stage(config, tmp_path):
    ev = Evaluator(config, tmp_path / "c", backend="python:tests.backends:counting",
                   executor="dask", jobs=2)
    s = run_pb(config, tmp_path / "c" / "pb", evaluator=ev)
    assert s.n_used == 12


def test_a_stage_runs_on_a_dask_scheduler_named_by_address(tmp_path, monkeypatch):
    from distributed import LocalCluster
    monkeypatch.chdir(tmp_path)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        r = CliRunner().invoke(main, ["run-pb", "--executor", "dask", "--scheduler", cluster.scheduler_address,
                                      "--backend", "python:strawcal.standin:paper_response", "--name", "d",
                                      "--quiet"])
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "runs/d/pb/summary.json").read_text())["n_used"] == 12


def test_campaign_cli_with_the_paper_standin(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(main, ["campaign", "--backend", "python:strawcal.standin:paper_response",
                                  "--name", "s", "--quiet"])
    v = json.loads((tmp_path / "runs/s/verify/summary.json").read_text())
    assert r.exit_code == (0 if v["verdict"] == "verified" else 3), r.output  # as verify's
    assert f"verdict: {v['verdict']}" in r.output
    rep = (tmp_path / "runs/s/report/report.md").read_text()
    assert "Calibrated parameter set" in rep and "fresh seeds give" in rep and "| calibrated |" in rep
    assert "Density mode bulk-matched" in rep and "45.82 kg/m3" in rep
    assert (tmp_path / "runs/s/report/report.html").is_file()
    assert abs(v["mean_angle_deg"] - 42.3) < 1.0


def test_a_bo_campaign_says_its_verdict_and_exits_0_only_when_verified(tmp_path, monkeypatch):
    # it printed no verdict and exited 0 either way, where calibrate --method bo exits 3
    monkeypatch.chdir(tmp_path)
    standin = ["--method", "bo", "--backend", "python:strawcal.standin:paper_response", "--quiet"]
    r = CliRunner().invoke(main, ["campaign", *standin, "--out", "on"])
    v = json.loads((tmp_path / "on/bo/summary.json").read_text())["verification"]
    assert v["verdict"] == "verified" and r.exit_code == 0, r.output
    assert "verdict: verified; store the calibrated set" in r.output
    # a target the stand-in cannot reach: no verification within the budget
    r = CliRunner().invoke(main, ["campaign", *standin, "--out", "off", "--set", "campaign.target_angle_deg=60",
                                  "--set", "campaign.bo_budget=20"])
    assert r.exit_code == 3 and "verdict: none, no verification ran" in r.output, r.output
    assert (tmp_path / "off/report/report.md").is_file()


def test_slurm_job_script_is_rendered_from_validated_settings(tmp_path):
    from strawcal.config import load_config
    from strawcal.errors import ConfigError
    from strawcal.executors import slurm_job_script

    cfg = load_config(overrides={"slurm.queue": "compute", "slurm.account": "dem-lab",
                                 "slurm.memory_gb": 6, "slurm.walltime": "1-02:00:00",
                                 "slurm.cores_per_job": 2})
    script = slurm_job_script(cfg.slurm)
    for line in ("#SBATCH -p compute", "#SBATCH -A dem-lab", "#SBATCH --cpus-per-task=2",
                 "#SBATCH -t 1-02:00:00", "#SBATCH -J strawcal-worker"):
        assert line in script
    assert "--mem=6G" in script and "127.0.0.1" in script
    with pytest.raises(ConfigError, match="slurm.queue"):
        load_config(overrides={"slurm.queue": "x; rm -rf /"})
    with pytest.raises(ConfigError, match="Slurm time limit"):
        load_config(overrides={"slurm.walltime": "forever"})


def test_screening_narrows_the_factor_that_makes_columns_stand(config, tmp_path):
    """A backend whose column 'stands' at high surface energy: PB halves G's range and redoes."""
    import json as _json

    from strawcal.stages.steepest import run_steepest

    ev = Evaluator(config, tmp_path / "c", backend="python:tests.backends:standing_at_high_g", jobs=2)
    s = run_pb(config, tmp_path / "c" / "pb", evaluator=ev)
    assert s.narrowed[0]["factor"] == "G"
    assert s.narrowed[0]["to"] == [0.01, 0.06]
    assert s.factors["G"]["high"] == 0.06 and s.n_used == 12
    assert (tmp_path / "c" / "pb" / "results_round1.csv").is_file()
    st = run_steepest(config, tmp_path / "c" / "steepest", pb_dir=tmp_path / "c" / "pb",
                      factors=["C", "G"], evaluator=ev)
    steps = _json.loads((tmp_path / "c" / "steepest" / "summary.json").read_text())["steps"]
    assert max(r["G"] for r in steps) <= 0.06 + 1e-12 and st.best_step >= 1


def test_bo_calibrates_the_standin_with_few_simulations(config, tmp_path):
    from strawcal.stages.bo import run_bo

    ev = Evaluator(config, tmp_path / "c", backend="python:strawcal.standin:paper_response", jobs=2)
    # 40: later sets are tested at falling levels (strawcal.verdict.sequential_alpha); here the
    # sixth set, at 0.12 %, verified after 30 simulations with 0.015 deg to spare, too little to
    # count on across machines (the GP's last bits differ), so there is room for one set more
    s = run_bo(config, tmp_path / "c" / "bo", ev, factors=["C", "E", "G"], budget=40)
    assert s.success and s.simulations_used <= 40
    v = s.verification
    assert abs(v["mean_angle_deg"] - 42.3) <= 0.423 and v["n"] >= 3
    # the stand-in's noise is 0.25 deg: the GP's estimate must be of that order
    assert 0.05 < s.noise["gp_white_noise_sd_deg"] < 0.8
    ident = s.identifiability
    assert ident["reachable"] and ident["n_samples"] > 10
    assert (tmp_path / "c" / "bo" / "history.csv").is_file()
    assert (tmp_path / "c" / "bo" / "target_surface.png").is_file()
    from strawcal.standin import noiseless
    full = {**config.space.defaults(), **v["parameters"]}
    assert abs(noiseless(full) - 42.3) < 0.6  # the verified point really is near the target


def test_bo_in_a_screened_campaign_takes_at_most_the_largest_significant_effects(config, paper, tmp_path):
    """Table 6 screened at p < 0.9 makes more than three factors significant; BO in that
    campaign searches the three largest (campaign.max_surface_factors), as steepest ascent does."""
    from strawcal.stages.bo import run_bo_stage

    pb = run_pb(config, tmp_path / "c" / "pb", responses=paper / "table6_pb.csv", coded=True, alpha=0.9)
    assert len(pb.significant) > 3
    ev = Evaluator(config, tmp_path / "c", backend="python:strawcal.standin:paper_response", jobs=2)
    s = run_bo_stage(config, tmp_path / "c", ev, budget=12)
    assert s.factors == ["C", "G", "E"] == [c for c in pb.ranking if c in pb.significant][:3]


def test_bo_fits_heaps_only_and_a_lump_in_its_verification_caps_the_verdict(config, tmp_path):
    """Every third seed partly stands (a 54.25 deg lump with walls): the GP learns the heaps'
    0.25 deg noise, not the lumps', and a verification set with lumps is never verified."""
    from strawcal.stages.bo import run_bo

    ev = Evaluator(config, tmp_path / "c", backend="python:tests.backends:partly_standing_every_third_seed", jobs=2)
    s = run_bo(config, tmp_path / "c" / "bo", ev, factors=["C", "E", "G"], budget=30)
    h = pd.read_csv(tmp_path / "c" / "bo" / "history.csv")
    assert h["partly_standing"].equals(h["seed"] % 3 == 0) and h["partly_standing"].any()
    assert set(h.loc[h["partly_standing"], "angle"]) == {54.25}  # kept, flagged
    assert 0.05 < s.noise["gp_white_noise_sd_deg"] < 0.8
    lumpy = [a for a in s.attempts if a["n_partly_standing"]]
    assert lumpy and all(a["verdict"] != "verified" for a in lumpy)
    assert all(abs(a["mean_angle_deg"] - 54.25) > 5 for a in lumpy)  # the heaps' mean
    from strawcal.report import write_report
    v = s.verification
    rep = write_report(config, tmp_path / "c").read_text()
    heaps = f"over {v['n_ok']} heaps" + (f" of {v['n']} runs" if v["n_ok"] != v["n"] else "")
    assert f"The verification set gave {v['mean_angle_deg']:.2f} +- {v['sd_angle_deg']:.2f} deg {heaps} " in rep
    assert "Verified " not in rep  # a set with lumps is never verified, and the report does not say so


def test_bo_sizes_verification_to_the_noise_and_says_what_it_resolves(config, tmp_path):
    """At 5 deg of seed noise a 1 % verification needs ~230 seeds: the search says so, keeps the
    end of the budget for the largest allowed set, and reports its confidence interval."""
    from strawcal.stages.bo import run_bo

    ev = Evaluator(config, tmp_path / "c", backend="python:tests.backends:noisy_g_trend", jobs=2)
    said = []
    s = run_bo(config, tmp_path / "c" / "bo", ev, factors=["C", "G"], budget=26, max_verify=10,
               log=said.append)
    design = s.verification_design
    assert design["seeds_needed"] > 50 and design["max_verify"] == 10
    from strawcal.verdict import resolvable_deg
    assert design["resolvable_deg"] == pytest.approx(resolvable_deg(design["noise_sd_deg"], 10))
    # TOST with power 0.8 at n = 10: (t_0.95 + t_0.8, 9 df) sd / sqrt(10)
    assert design["resolvable_deg"] == pytest.approx((1.833 + 0.883) * design["noise_sd_deg"] / 10**0.5, rel=1e-3)
    assert 2.5 < design["noise_sd_deg"] < 8.0
    assert any("needs about" in m and "bo_max_verify" in m for m in said)
    v = s.verification
    assert v is not None and 5 <= v["n"] <= 10 and s.simulations_used == 26
    h = pd.read_csv(tmp_path / "c" / "bo" / "history.csv")
    assert h["seed"].is_unique  # every verification seed is fresh
    lo, hi = v["ci95_deg"]
    assert lo < v["mean_angle_deg"] < hi and v["target_in_ci95"] == (lo <= 42.3 <= hi)
    # at this noise +-0.42 deg cannot be shown: never "verified"; consistent iff the CI holds 42.3
    assert v["verdict"] == ("consistent" if lo <= 42.3 <= hi else "rejected") and not s.success
    assert v["relative_error_percent"] == pytest.approx(100 * abs(v["mean_angle_deg"] - 42.3) / 42.3)
    # the true surface is G = 0.0587 for every C: the verified G must be near it
    g = v["parameters"]["jkr_surface_energy"]
    assert abs(35.0 + 150.0 * (g - 0.01) - 42.3) < 4.0
    assert len(s.attempts) >= 1 and s.attempts[-1] == v
    # G's interval: the values the GP puts within the CI half-width h of the target; the true
    # slope is 150 deg per J/m2, so its width is about 2 h / 150
    iv = s.parameter_intervals["jkr_surface_energy"]
    h = (hi - lo) / 2
    assert iv["low"] <= g <= iv["high"]
    assert iv["clipped"] or 0.4 < (iv["high"] - iv["low"]) / (2 * h / 150.0) < 2.5
    span = s.identifiability["span_percent"]  # G is pinned, C (no effect) is free
    assert span["jkr_surface_energy"] < 30 and span["rolling_friction_straw_straw"] > 80


def test_bo_reports_an_unreachable_target(config, tmp_path):
    from strawcal.stages.bo import run_bo

    ev = Evaluator(config, tmp_path / "c", backend="python:strawcal.standin:paper_response", jobs=2)
    s = run_bo(config, tmp_path / "c" / "bo", ev, factors=["C", "E", "G"], budget=14, target=80.0)
    assert not s.success and s.simulations_used == 14
    assert s.identifiability["reachable"] is False


def test_report_lists_failed_runs_and_retry_failed_reruns_only_them(config, tmp_path, monkeypatch):
    from strawcal.report import write_report

    log = tmp_path / "calls.txt"
    monkeypatch.setenv("STRAWCAL_TEST_CALLS", str(log))
    ev = Evaluator(config, tmp_path / "c", backend="python:tests.backends:flaky_then_counting", jobs=2)
    monkeypatch.setenv("STRAWCAL_TEST_FLAKY", "1")
    with pytest.raises(Exception, match="only 6 of 12"):
        run_pb(config, tmp_path / "c" / "pb", evaluator=ev)
    rep = write_report(config, tmp_path / "c").read_text()
    assert rep.count("backend raised RuntimeError: simulated crash") == 6
    monkeypatch.setenv("STRAWCAL_TEST_FLAKY", "0")
    n_before = len(calls(log))
    with pytest.raises(Exception, match="only 6 of 12"):  # without --retry-failed: kept as failed
        run_pb(config, tmp_path / "c" / "pb", evaluator=ev)
    assert len(calls(log)) == n_before
    ev_retry = Evaluator(config, tmp_path / "c", backend="python:tests.backends:flaky_then_counting",
                         jobs=2, retry_failed=True)
    s = run_pb(config, tmp_path / "c" / "pb", evaluator=ev_retry)
    assert len(calls(log)) == n_before + 6 and s.n_used == 12
    kept = [json.loads(p.read_text()) for p in
            (tmp_path / "c" / "runs" / "failed-attempts").glob("*/1/result.json")]
    assert len(kept) == 6 and all("simulated crash" in r["reason"] for r in kept)
    assert not (tmp_path / "c" / "pb.failed").exists()  # a complete stage clears the failed one


def test_fake_liggghts_faults_then_sigkill_then_resume(tmp_path):
    """The LIGGGHTS backend end to end with a fake binary that crashes, hangs and writes garbage
    on given calls; the campaign is SIGKILLed part-way and resumed."""
    state = tmp_path / "calls.txt"
    wrapper = tmp_path / "bin" / "liggghts"
    wrapper.parent.mkdir()
    wrapper.write_text(f'#!/bin/sh\nexec {sys.executable} {ROOT / "tests" / "fake_liggghts.py"} "$@"\n')
    wrapper.chmod(0o755)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "STRAWCAL_LIGGGHTS": str(wrapper),
           "FAKE_LIGGGHTS_STATE": str(state), "FAKE_LIGGGHTS_SLEEP": "0.5",
           "FAKE_LIGGGHTS_PLAN": json.dumps({"2": "crash", "4": "hang", "6": "garbage"})}
    argv = [sys.executable, "-m", "strawcal_cli.main", "run-pb", "--fidelity", "tiny", "--jobs", "1",
            "--set", "fidelity.tiny.timeout_s=2", "--set", 'material.straw.density_mode="particle"',
            "--set", "campaign.shared_packings=false", "--name", "f", "--quiet"]
    sigkill_after_calls(argv, tmp_path, env, state, 8)
    store = tmp_path / "runs/f/runs"
    before = {f.parent.name: f.read_text() for f in store.glob("*/result.json")}
    assert 6 <= len(before) < 12
    statuses = sorted(json.loads(t)["status"] for t in before.values())
    assert statuses.count("failed") == 2 and statuses.count("timeout") == 1

    env["FAKE_LIGGGHTS_SLEEP"] = "0"
    r = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    after = {f.parent.name: f.read_text() for f in store.glob("*/result.json")}
    assert len(after) == 12
    assert all(after[k] == v for k, v in before.items())  # nothing finished was lost or redone
    ran = [line.split()[1] for line in calls(state)]
    assert set(ran) == set(after)  # every run folder ran; only the killed one ran twice
    assert len(ran) - len(set(ran)) <= 1
    results = {k: json.loads(v) for k, v in after.items()}
    reasons = {r["status"]: r["reason"] for r in results.values() if r["status"] != "ok"}
    assert "Lost atoms" in reasons["failed"] or "without reaching" in reasons["failed"]
    assert "timeout" in reasons["timeout"] and all("log:" in v for v in reasons.values())

    rep = subprocess.run([sys.executable, "-m", "strawcal_cli.main", "report", "--name", "f"],
                         cwd=tmp_path, env=env, capture_output=True, text=True)
    assert rep.returncode == 0, rep.stderr
    md = (tmp_path / "runs/f/report/report.md").read_text()
    failed_section = md.split("## Failed runs")[1]
    assert failed_section.count("| pb |") == 3 and "timeout" in failed_section


def test_make_bo_calibrates_then_reports_and_a_second_make_reruns_nothing(tmp_path):
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}"}
    cmd = ["make", "-f", str(ROOT / "Makefile"), "bo", "CAMPAIGN=mk", "FIDELITY=quick",
           "EXTRA=--backend python:strawcal.standin:paper_response --quiet"]
    first = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stdout + first.stderr
    assert "strawcal calibrate" in first.stdout and "verified after" in first.stdout
    summary = json.loads((tmp_path / "runs" / "mk" / "bo" / "summary.json").read_text())
    assert summary["success"] and (tmp_path / "runs" / "mk" / "report" / "report.md").is_file()
    n_runs = len(list((tmp_path / "runs" / "mk" / "runs").iterdir()))
    second = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert second.returncode == 0 and "strawcal calibrate" not in second.stdout
    assert len(list((tmp_path / "runs" / "mk" / "runs").iterdir())) == n_runs


def _use_fake_liggghts(tmp_path, monkeypatch):
    """Point strawcal at tests/fake_liggghts.py; return the file that logs its calls."""
    state = tmp_path / "calls.txt"
    wrapper = tmp_path / "bin" / "liggghts"
    wrapper.parent.mkdir()
    wrapper.write_text(f'#!/bin/sh\nexec {sys.executable} {ROOT / "tests" / "fake_liggghts.py"} "$@"\n')
    wrapper.chmod(0o755)
    monkeypatch.setenv("STRAWCAL_LIGGGHTS", str(wrapper))
    monkeypatch.setenv("FAKE_LIGGGHTS_STATE", str(state))
    return state


def test_a_failed_shared_packing_fails_its_points_as_data_and_retry_redoes_it(tmp_path, monkeypatch):
    """The shared packing of a seed crashes: every point with that seed is a recorded failed
    run naming the packing and its log; --retry-failed fills the packing again and runs them."""
    from strawcal.config import load_config

    state = _use_fake_liggghts(tmp_path, monkeypatch)
    monkeypatch.setenv("FAKE_LIGGGHTS_PLAN", json.dumps({"1": "crash"}))
    cfg = load_config(overrides={"material.straw.density_mode": "particle"})
    pts, seeds = [{"G": 0.02}, {"G": 0.05}], [1, 1]
    res = Evaluator(cfg, tmp_path / "c", fidelity="tiny", jobs=1, shared_packings=True).evaluate(pts, seeds, "t")
    assert len(calls(state)) == 1  # only the packing ran
    for r in res:
        assert r["status"] == "failed" and "its shared packing" in r["reason"] and "Lost atoms" in r["reason"]
        assert r["log_path"].endswith("log.liggghts") and r["packing_id"]
        assert (tmp_path / "c" / "runs" / r["run_id"] / "result.json").is_file()
    again = Evaluator(cfg, tmp_path / "c", fidelity="tiny", jobs=1, shared_packings=True).evaluate(pts, seeds, "t")
    assert [r["status"] for r in again] == ["failed", "failed"] and len(calls(state)) == 1  # kept
    monkeypatch.setenv("FAKE_LIGGGHTS_PLAN", "{}")
    retry = Evaluator(cfg, tmp_path / "c", fidelity="tiny", jobs=1, shared_packings=True,
                      retry_failed=True).evaluate(pts, seeds, "t")
    assert all(r["status"] == "ok" for r in retry), [r["reason"] for r in retry]
    assert len(calls(state)) == 4  # the packing again, then the two points from it
    assert all((tmp_path / "c" / "runs" / r["run_id"] / "packing.restart").is_file() for r in retry)



# the thermo rows of a run that threw 95 % of its spheres out of the domain, which strawcal
# recorded as ok before it counted lost spheres (5a0afdc; the deck ignores lost atoms)
_BLOWN_UP_ROWS = "    Step    Atoms    vrms    top\n     100     2000   0.1   0.1\n     200      100   15.0   0.5\n"


def test_a_stored_run_that_blew_up_is_found_on_reuse_and_retry_redoes_it(tmp_path, monkeypatch):
    """A reused run is checked again against today's blow-up rules: one recorded ok whose log
    shows a blow-up becomes a recorded unstable run in place (no call); --retry-failed redoes it."""
    from strawcal.config import load_config

    state = _use_fake_liggghts(tmp_path, monkeypatch)
    cfg = load_config(overrides={"material.straw.density_mode": "particle"})

    def evaluate(**kw):
        ev = Evaluator(cfg, tmp_path / "c", fidelity="tiny", jobs=1, shared_packings=False, **kw)
        return ev.evaluate([{"G": 0.05}], [1], "t")[0]

    ok = evaluate()
    run = tmp_path / "c" / "runs" / ok["run_id"]
    assert ok["status"] == "ok" and evaluate() == ok and len(calls(state)) == 1  # a healthy log passes
    with open(run / "log.liggghts", "a") as fh:
        fh.write(_BLOWN_UP_ROWS)
    again = evaluate()
    assert again["status"] == "unstable" and again["angle_deg"] is None and len(calls(state)) == 1
    assert again["reason"].startswith("1900 of 2000 spheres left the domain (95 %")
    assert f"found when the run was reused: strawcal {ok['strawcal_version']} had recorded ok at " \
           f"{ok['angle_deg']:.2f} deg; log: {run / 'log.liggghts'}" in again["reason"]
    assert json.loads((run / "result.json").read_text()) == again and evaluate() == again
    retry = evaluate(retry_failed=True)
    assert retry["status"] == "ok" and len(calls(state)) == 2
    kept = json.loads((tmp_path / "c" / "runs" / "failed-attempts" / ok["run_id"] / "1" / "result.json").read_text())
    assert kept == again  # the unstable record and its log are kept beside the new run


def test_a_cached_density_match_that_averaged_a_blown_up_fill_is_matched_again(tmp_path, monkeypatch):
    from strawcal import density, simulate
    from strawcal.config import load_config

    _use_fake_liggghts(tmp_path, monkeypatch)
    cfg = load_config()
    home = tmp_path / "key"
    home.mkdir()
    match = density.DensityMatch("bulk-matched", "tiny", 120.0, 46.1, 46.0, 3.0,
                                 ({"particle_density_kg_m3": 120.0},), "key")
    density.atomic_write_json(home / density.RECORD_NAME, match.to_json())
    for seed in density.CALIBRATION_SEEDS:
        (home / f"step1_seed{seed}").mkdir()
        (home / f"step1_seed{seed}" / "log.liggghts").write_text("STRAWCAL phase=filled step=1\n")
    fills = []
    monkeypatch.setattr(simulate, "execute_run", lambda *a, **k: fills.append(a) or 1 / 0)
    said = []
    cfg_out, found = density._match(cfg, "tiny", home, "v", "key", None, 1, said.append)
    assert found == match and cfg_out.straw.density_kg_m3 == 120.0 and not fills  # healthy: reused
    seed = density.CALIBRATION_SEEDS[-1]
    with open(home / f"step1_seed{seed}" / "log.liggghts", "a") as fh:
        fh.write(_BLOWN_UP_ROWS)
    with pytest.raises(ZeroDivisionError):  # it fills again (the stand-in fill raises)
        density._match(cfg, "tiny", home, "v", "key", None, 1, said.append)
    assert fills and not (home / density.RECORD_NAME).exists()
    assert f"rests on a fill that blew up (step1_seed{seed}: 1900 of 2000 spheres left" in said[0]


def test_a_timeout_while_resting_on_keeps_the_run_and_the_checkpoints_it_reached(tmp_path, monkeypatch):
    """LIGGGHTS is killed for its timeout after the rest criterion stopped the run, while it
    rests on to its second checkpoint: the run keeps its own angle and the first checkpoint,
    and says that the second was not reached and why (its half-written dump is not read)."""
    from strawcal.config import load_config

    _use_fake_liggghts(tmp_path, monkeypatch)
    monkeypatch.setenv("FAKE_LIGGGHTS_PLAN", json.dumps({"1": "rest-hang"}))
    cfg = load_config(overrides={"material.straw.density_mode": "particle",
                                 "fidelity.tiny.rest_checkpoints_s": [0.5, 2.0],
                                 "fidelity.tiny.timeout_s": 3})
    (r,) = Evaluator(cfg, tmp_path / "c", fidelity="tiny", jobs=1, shared_packings=False).evaluate(
        [{"G": 0.05}], [1], "t")
    assert r["status"] == "ok" and r["angle_deg"] > 10
    assert "timeout" in r["reason"] and "resting on to the checkpoints" in r["reason"]
    first, second = r["rest_checkpoints"]
    assert first["image_angle_deg"] == pytest.approx(r["angle_deg"])  # the fake's pile does not move
    assert first["after_lift_s"] == 0.5 and "error" not in first
    assert second["error"].startswith("not reached: LIGGGHTS ran past the 3 s timeout")
    assert r["simulated_time_s"] == pytest.approx(first["time_s"])

def test_one_significant_factor_still_gives_a_response_surface(config, tmp_path):
    """PB finds G alone: steepest ascent takes the next largest effect too, so the CCD has the
    two factors a response surface needs (and says why)."""
    from strawcal.stages.ccd import run_ccd
    from strawcal.stages.steepest import run_steepest

    ev = Evaluator(config, tmp_path / "c", backend="python:tests.backends:g_only", jobs=2)
    pb = run_pb(config, tmp_path / "c" / "pb", evaluator=ev)
    assert pb.significant == ["G"]
    st = run_steepest(config, tmp_path / "c" / "steepest", pb_dir=tmp_path / "c" / "pb", evaluator=ev)
    assert "a response surface needs 2 factors" in st.factor_choice
    assert set(st.ccd_region) == {"G", pb.ranking[1]}
    ccd = run_ccd(config, tmp_path / "c" / "ccd", steepest_dir=tmp_path / "c" / "steepest", evaluator=ev)
    assert ccd.n_used == 4 + 4 + config.campaign.ccd_center_points


def test_the_classic_chain_fits_heaps_only_and_names_the_lumps_it_left_out(config, tmp_path):
    """Where B and G are both high the column partly stands (a 58 deg lump): PB, the CCD and
    the surrogates keep the lump in results.csv, flagged, and fit the heaps alone."""
    from strawcal.analysis.models import pb_anova
    from strawcal.stages.ccd import run_ccd
    from strawcal.stages.psobp import load_ccd_data

    ev = Evaluator(config, tmp_path / "c", backend="python:tests.backends:lumps_at_high_b_and_g", jobs=2)
    pb = run_pb(config, tmp_path / "c" / "pb", evaluator=ev)
    t = pd.read_csv(tmp_path / "c" / "pb" / "results.csv")
    lumps = t[t["partly_standing"]]
    assert len(lumps) == 3 and set(lumps["angle"]) == {58.0} and set(lumps["status"]) == {"ok"}
    assert pb.n_partly_standing == 3 and pb.n_used == 9 and not pb.narrowed
    assert sorted(pb.dropped) == sorted(f"run {r}: partly standing (58.00 deg averages a wall and a slope; "
                                        "not a heap, left out)" for r in lumps["run"])
    heaps = t[~t["partly_standing"]]
    codes = list(pb.factors)
    x = heaps[[f"{c}_coded" for c in codes]].set_axis(codes, axis=1).reset_index(drop=True)
    assert pb.effects == pytest.approx(pb_anova(x, heaps["angle"].to_numpy(), pb.alpha).effects.to_dict())
    ccd = run_ccd(config, tmp_path / "c" / "ccd", factors=["B", "G"], evaluator=ev)
    assert ccd.n_runs == 17 and ccd.n_used == 16 and "partly standing" in ccd.dropped[0]
    # the surrogates (PSO-BP, the GP, the quadratic's CV) read the CCD's results.csv
    _, y, _, _, dropped, _ = load_ccd_data(config, responses=None, coded=False,
                                           ccd_dir=tmp_path / "c" / "ccd", factors=None)
    assert len(y) == 16 and 58.0 not in y and dropped == [
        "line 5: partly standing (58.00 deg averages a wall and a slope; not a heap, left out)"]


def test_two_density_matches_at_once_run_the_fills_once(tmp_path, monkeypatch):
    """Two processes (here threads) that need the same bulk-density match: the second waits
    for the first and reads its record; no fill runs twice or is deleted under the other."""
    import threading

    from strawcal.config import load_config
    from strawcal.density import resolve_density

    state = _use_fake_liggghts(tmp_path, monkeypatch)
    monkeypatch.setenv("FAKE_LIGGGHTS_SLEEP", "0.3")
    cfg = load_config()
    out = []
    threads = [threading.Thread(target=lambda: out.append(resolve_density(cfg, "tiny", tmp_path / "d")[1]))
               for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(out) == 2 and out[0] == out[1] and out[0].mode == "bulk-matched"
    assert abs(out[0].bulk_density_kg_m3 - 45.82) <= 0.03 * 45.82
    assert len(calls(state)) == 2 * len(out[0].steps)  # one match's fills, not two


def test_the_config_flank_band_is_the_band_simulations_and_measure_fit(tmp_path, monkeypatch):
    """campaign.flank_band_low/high reach the silhouettes' fit (result.json says which band,
    and its inputs record it), change the run id only when off the 20-80 % default (older
    runs keep theirs), and are what `strawcal measure --config` fits a photo with."""
    from strawcal.config import load_config
    from strawcal.deck import RunSpec, run_id_for, run_inputs

    _use_fake_liggghts(tmp_path, monkeypatch)
    band = ["--set", "campaign.flank_band_low=0.5", "--set", "campaign.flank_band_high=1.0"]
    results = {}
    for name, extra in (("plain", []), ("upper", band)):
        r = CliRunner().invoke(main, ["simulate", "--fidelity", "tiny", "--out", str(tmp_path / name),
                                      "--set", 'material.straw.density_mode="particle"', *extra])
        assert r.exit_code == 0, r.output
        results[name] = json.loads((tmp_path / name / "result.json").read_text())
    assert "20-80 % band" in results["plain"]["image"]["method"]
    assert "50-100 % band" in results["upper"]["image"]["method"]
    assert results["plain"]["inputs"]["flank_band"] == [0.2, 0.8]
    assert results["upper"]["inputs"]["flank_band"] == [0.5, 1.0]
    plain = load_config(overrides={"material.straw.density_mode": "particle"})
    upper = load_config(overrides={"material.straw.density_mode": "particle", "campaign.flank_band_low": 0.5,
                                   "campaign.flank_band_high": 1.0})
    assert "flank_band" not in run_inputs(plain, "tiny", hashed=True)
    spec = RunSpec(parameters={}, seed=1, fidelity="tiny")
    assert run_id_for(plain, spec, "3.8.0") != run_id_for(upper, spec, "3.8.0")
    # measure fits a photo with the config's band, as --band would
    view = sorted((tmp_path / "upper" / "views").glob("view_*.png"))[0]
    cfg = tmp_path / "band.toml"
    cfg.write_text("[campaign]\nflank_band_low = 0.5\nflank_band_high = 1.0\n")
    by_config = CliRunner().invoke(main, ["measure", str(view), "--config", str(cfg), "--json"])
    by_option = CliRunner().invoke(main, ["measure", str(view), "--band", "0.5,1", "--json"])
    assert by_config.exit_code == 0 and by_option.exit_code == 0, by_config.output + by_option.output
    assert json.loads(by_config.output) == json.loads(by_option.output)
    assert json.loads(by_config.output)["band"] == [0.5, 1.0]
