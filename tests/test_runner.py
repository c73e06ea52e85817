"""Faults: a fake `liggghts` that crashes, hangs or writes garbage; a missing binary."""

import json

import pytest
from click.testing import CliRunner
from strawcal_cli.main import main


def _simulate(tmp_path, *extra):
    out = tmp_path / "run"
    # particle mode: a fake binary cannot do the fill-only runs of a bulk-density match
    r = CliRunner().invoke(main, ["simulate", "--fidelity", "tiny", "--out", str(out),
                                  "--set", 'material.straw.density_mode="particle"', *extra])
    return r, out


def test_crash_is_a_failed_run_with_reason(fake_liggghts, tmp_path):
    fake_liggghts('echo "ERROR: Lost atoms: original 500 current 3 (./src/thermo.cpp:1)" > log.liggghts; exit 1')
    r, out = _simulate(tmp_path)
    assert r.exit_code == 3
    res = json.loads((out / "result.json").read_text())
    assert res["status"] == "failed"
    assert "LIGGGHTS error: Lost atoms" in res["reason"] and "log.liggghts" in res["reason"]
    assert res["angle_deg"] is None
    assert "reason: LIGGGHTS error" in r.output


def test_hang_is_killed_at_the_timeout(fake_liggghts, tmp_path):
    fake_liggghts("sleep 60")
    r, out = _simulate(tmp_path, "--set", "fidelity.tiny.timeout_s=1.5")
    assert r.exit_code == 3
    res = json.loads((out / "result.json").read_text())
    assert res["status"] == "timeout" and "1.5 s timeout" in res["reason"]
    assert res["wall_time_s"] < 10


def test_garbage_output_is_not_a_result(fake_liggghts, tmp_path):
    fake_liggghts("head -c 2000 /dev/urandom | base64; exit 0")
    r, out = _simulate(tmp_path)
    assert r.exit_code == 3
    res = json.loads((out / "result.json").read_text())
    assert res["status"] == "failed" and "without reaching the end of the deck" in res["reason"]


def test_blow_up_is_unstable(fake_liggghts, tmp_path):
    fake_liggghts('echo "STRAWCAL phase=settled step=100 vrms=nan top=0.1" > log.liggghts; '
                  'echo "STRAWCAL phase=done step=200" >> log.liggghts; exit 0')
    r, out = _simulate(tmp_path)
    res = json.loads((out / "result.json").read_text())
    assert res["status"] == "unstable" and "nan" in res["reason"]


def _thermo_log(*rows_and_lines: str, then: str = "exit 0") -> str:
    """A shell body writing a LIGGGHTS-like log.liggghts (thermo tables and the deck's prints),
    then running ``then``."""
    lines = []
    for item in rows_and_lines:
        lines.append("    Step    Atoms           vrms            top" if item == "table" else item)
    return "printf '%s\\n' " + " ".join(f"'{x}'" for x in lines) + " > log.liggghts; " + then


def test_spheres_thrown_out_of_the_domain_are_unstable_not_ok(fake_liggghts, tmp_path):
    # the deck ignores lost atoms, so a run blown up by too large a step ends "normally" with a
    # few hundred of its spheres left (seen at standard at 0.3 of the Rayleigh time)
    fake_liggghts(_thermo_log(
        "table", "       1    21084   0.0001   0.53", "    6427    21084   1.15   0.43",
        "WARNING: time step way too large - particles relativley move further than the minimum "
        "radius in one step (./src/fix_check_timestep_gran.cpp:226)",
        "    9181      954   15.07   0.54", "Loop time of 1 on 1 procs for 9181 steps with 954 atoms",
        "STRAWCAL phase=settled step=9181 vrms=0.5 top=0.12", "Deleted 0 atoms, new total = 552",
        "table", "    9182      552   0.50   0.12", "Loop time of 1 on 1 procs for 1 steps with 552 atoms",
        "STRAWCAL phase=filled step=9182 top=0.12", "STRAWCAL phase=done step=9182"))
    r, out = _simulate(tmp_path)
    res = json.loads((out / "result.json").read_text())
    assert r.exit_code == 3 and res["status"] == "unstable" and res["angle_deg"] is None
    assert "20130 of 21084 spheres left the domain (95 %" in res["reason"]
    assert "timestep_rayleigh_fraction" in res["reason"]


def test_a_blow_up_is_stopped_while_liggghts_runs_not_at_the_end_of_the_deck(fake_liggghts, tmp_path,
                                                                            monkeypatch):
    # a blown-up standard run rested on with its few hundred spheres for 1,000-2,000 s; here the
    # fake hangs after the blow-up, so only the watch on the log ends it before the timeout
    import os

    from strawcal import runner
    monkeypatch.setattr(runner, "WATCH_INTERVAL_S", 0.05)
    fake_liggghts(_thermo_log(
        "table", "       1    21084   0.0001   0.53", "    9181      954   15.07   0.54",
        "Loop time of 1 on 1 procs for 9181 steps with 954 atoms", "table",
        "    9182      954   14.2   0.54", then="echo $$ > pid.txt; sleep 60"))
    r, out = _simulate(tmp_path, "--set", "fidelity.tiny.timeout_s=30")
    res = json.loads((out / "result.json").read_text())
    assert r.exit_code == 3 and res["status"] == "unstable", res["reason"]
    assert "20130 of 21084 spheres left the domain (95 %" in res["reason"]
    assert "strawcal stopped LIGGGHTS at step 9182" in res["reason"]
    child = int((out / "pid.txt").read_text())
    assert not os.path.exists(f"/proc/{child}") or "zombie" in open(f"/proc/{child}/status").read().lower()


def test_a_healthy_run_is_not_stopped_by_the_watch(fake_liggghts, tmp_path, monkeypatch):
    from strawcal import runner
    monkeypatch.setattr(runner, "WATCH_INTERVAL_S", 0.05)
    fake_liggghts(_thermo_log(  # the strike-off's removal is no loss; a partial last line is kept
        "table", "       1    21084   0.0001   0.53", "Loop time of 1 on 1 procs for 1 steps with 21084 atoms",
        "Deleted 3000 atoms, new total = 18084", "table", "       2    18000   0.0001   0.53",
        then="sleep 0.5; printf '       3    18000   0.0001   0.5' >> log.liggghts; sleep 0.5; exit 7"))
    r, out = _simulate(tmp_path)
    res = json.loads((out / "result.json").read_text())
    assert res["status"] == "failed" and "exited with status 7" in res["reason"]


def test_simulate_reports_each_phase_and_a_heartbeat_while_liggghts_runs(fake_liggghts, tmp_path,
                                                                          monkeypatch):
    from strawcal import runner
    monkeypatch.setattr(runner, "WATCH_INTERVAL_S", 0.05)
    monkeypatch.setattr(runner, "HEARTBEAT_S", 0.3)
    table = "    Step    Atoms           vrms            top"

    def add(*lines):
        return "printf '%s\\n' " + " ".join(f"'{x}'" for x in lines) + " >> log.liggghts; sleep 0.6; "
    fake_liggghts(add(table, "       1    2000   0.1   0.5", "Loop time of 1 on 1 procs for 1 steps")
                  + add(table, "    1750    2000   0.1   0.4", "Loop time of 1 on 1 procs for 1749 steps")
                  + add("STRAWCAL phase=settled step=1750 vrms=0.00340886660774847 top=0.2")
                  + add("STRAWCAL phase=filled step=1800 top=0.18", "STRAWCAL phase=lifted step=3000 vrms=0.3")
                  + add("STRAWCAL phase=rest reached=yes step=5000 vrms=0.004", "STRAWCAL phase=done step=5000")
                  + "exit 0")
    r, out = _simulate(tmp_path)
    lines = [x for x in r.output.splitlines() if x.startswith("  [")]
    assert any("step 1750" in x and "filling the cylinder" in x for x in lines), r.output  # a heartbeat
    said = [x.split("] ")[1].split()[0] for x in lines if "next:" in x]
    assert said == ["settled", "filled", "lifted", "rest", "done"], r.output
    assert "settled (rms velocity 0.00341 m/s) at step 1750" in r.output
    assert "rest (at rest, rms velocity 0.004 m/s)" in r.output and "next: measuring the pile" in r.output
    assert f"LIGGGHTS runs in {out}" in r.output


def test_a_failing_progress_callback_does_not_cost_the_run(fake_liggghts, tmp_path, monkeypatch):
    from strawcal import runner
    monkeypatch.setattr(runner, "WATCH_INTERVAL_S", 0.05)
    fake_liggghts(_thermo_log("STRAWCAL phase=settled step=1 vrms=0.1 top=0.1",
                              then="sleep 0.5; echo 'STRAWCAL phase=done step=2' >> log.liggghts; exit 0"))
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "in.repose").write_text("")
    calls = []

    def broken(p):
        calls.append(p.phase)
        raise BrokenPipeError("stderr closed")
    outcome = runner.run_liggghts(tmp_path / "run", "in.repose", 30, progress=broken)
    assert outcome.status == "ok" and "done" in outcome.phases and calls == ["settled"]


def test_the_strike_off_and_a_stray_straw_are_not_a_blow_up(tmp_path):
    from strawcal.runner import _instability, lost_spheres
    log = "\n".join([
        "    Step    Atoms           vrms            top", "       1    21084   0.0001   0.53",
        "   37926    21078   0.001   0.21",  # one straw of 6 spheres bounced out: counted
        "Loop time of 1 on 1 procs for 37926 steps with 21078 atoms",
        "STRAWCAL phase=settled step=37927 vrms=0.0009 top=0.2056",
        "Deleted 693 atoms, new total = 20385",  # the strike-off, and then the bodies it cut
        "    Step    Atoms           vrms            top", "   37927    20385   0.001   0.18",
        "   38829    20084   0.001   0.18", "Loop time of 1 on 1 procs for 903 steps with 20084 atoms",
        "STRAWCAL phase=filled step=38830 top=0.1798", "STRAWCAL phase=done step=84725"])
    assert lost_spheres(log) == (6, 21084)
    assert _instability(log, {}) is None
    # 1,500 spheres gone from the resting pile are no removal of the deck's: a blow-up
    rest = log.replace("STRAWCAL phase=done", "    Step    Atoms           vrms            top\n"
                       "   84000    18584   3.2   0.35\nLoop time of 9 on 1 procs for 84000 steps with "
                       "18584 atoms, finish time Mon Dec 21 00:30:43 2026\n"
                       "Setting up run at Mon Dec 21 00:31:17 2026\nSTRAWCAL phase=done")
    assert lost_spheres(rest) == (1506, 21084)
    assert _instability(rest, {}).startswith("1506 of 21084 spheres left the domain (7 %")
    # benchmarks/lost_spheres.py prints the same figures over a store's logs
    import subprocess
    import sys
    from pathlib import Path
    for name, text in (("healthy", log), ("blown", rest)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "log.liggghts").write_text(text)
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "lost_spheres.py"
    out = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True, text=True,
                         check=True).stdout
    assert "2 logs; the rule (more than 5 % of the spheres lost) flags 1" in out
    assert "largest loss it passes: 6 of 21084 spheres (0.03 %)" in out
    assert "FLAGGED 1506 of 21084 spheres (7.1 %)" in out and "blown" in out
    assert "the watch stops it at step 84000; the log went on 34 s after that" in out


def test_missing_liggghts_is_a_clear_error(monkeypatch, tmp_path):
    monkeypatch.setenv("STRAWCAL_LIGGGHTS", "/nonexistent/liggghts")
    r, out = _simulate(tmp_path)
    assert r.exit_code == 7
    assert "LIGGGHTS executable '/nonexistent/liggghts' was not found" in r.output
    assert "apt-get install -y liggghts" in r.output
    assert not out.exists()
    not_a_program = tmp_path / "liggghts.txt"
    not_a_program.write_text("not a program")
    monkeypatch.setenv("STRAWCAL_LIGGGHTS", str(not_a_program))
    r, out = _simulate(tmp_path)
    assert r.exit_code == 7 and f"'{not_a_program}' is not an executable file" in r.output
    assert not out.exists()


def test_each_exit_code_means_one_thing_and_the_help_lists_them():
    from strawcal import errors

    def subclasses(cls):
        return [cls] + [s for c in cls.__subclasses__() for s in subclasses(c)]

    codes = errors.exit_codes()
    for cls in subclasses(errors.StrawcalError)[1:]:
        # a written-but-unwanted result is 3, and the Makefile goes on after it: no error is 3
        assert cls.exit_code in codes and cls.exit_code != errors.EXIT_RESULT_NOT_WANTED, cls
    out = " ".join(CliRunner().invoke(main, ["--help"]).output.split())
    for code, text in codes.items():
        assert f"{code} {text}" in out, (code, out)


def test_make_stops_where_liggghts_is_missing(tmp_path):
    # the Makefile takes exit 3 for "written, but not verified" and goes on to the report; a
    # missing binary exited 3 too, so `make bo` went on and ended on "no campaign at ..."
    import os
    import subprocess
    from pathlib import Path
    makefile = Path(__file__).resolve().parents[1] / "Makefile"
    env = {**os.environ, "STRAWCAL_LIGGGHTS": "/nonexistent/liggghts"}
    p = subprocess.run(["make", "-f", str(makefile), "bo", "CAMPAIGN=nobinary"], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=300)
    out = p.stdout + p.stderr
    assert p.returncode != 0 and "LIGGGHTS executable '/nonexistent/liggghts' was not found" in out, out
    assert "strawcal report" not in out and "no campaign at" not in out, out
    assert not (tmp_path / "runs" / "nobinary").exists()


def test_existing_output_is_never_overwritten(fake_liggghts, tmp_path):
    fake_liggghts("exit 0")
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "result.json").write_text("{}")
    r, _ = _simulate(tmp_path)
    assert r.exit_code == 2 and "is not empty" in r.output


def test_sigterm_kills_the_liggghts_children(fake_liggghts, tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    script = fake_liggghts("echo $$ > pid.txt; sleep 60")
    env = {**os.environ, "STRAWCAL_LIGGGHTS": str(script)}
    p = subprocess.Popen([sys.executable, "-m", "strawcal_cli.main", "simulate", "--fidelity", "tiny",
                          "--set", 'material.straw.density_mode="particle"',
                          "--out", str(tmp_path / "run")], env=env, stderr=subprocess.PIPE, text=True)
    pid_file = tmp_path / "run" / "pid.txt"
    deadline = time.time() + 30
    while not (pid_file.exists() and pid_file.read_text().strip()) and time.time() < deadline:
        time.sleep(0.05)
    child = int(pid_file.read_text())
    p.send_signal(signal.SIGTERM)
    assert p.wait(timeout=20) == 143
    time.sleep(0.3)
    alive = os.path.exists(f"/proc/{child}") and "zombie" not in open(f"/proc/{child}/status").read().lower()
    assert not alive, "the LIGGGHTS child outlived a SIGTERM'd strawcal"
    assert not (tmp_path / "run" / "result.json").exists()


def test_flexible_stems_reads_liggghts_output_with_stray_bytes(fake_liggghts, tmp_path):
    # the real binary once printed a 0xa0 byte in an error message, which crashed the script
    import importlib.util
    from pathlib import Path

    script = fake_liggghts("printf 'ERROR: Invalid angle style \\240\\n'; exit 1")
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "flexible_stems.py"
    spec = importlib.util.spec_from_file_location("flexible_stems", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    (tmp_path / "w").mkdir()
    out = mod._run(str(script), tmp_path / "w", "angle_style harmonic\n")
    assert out.returncode == 1 and "ERROR: Invalid angle style \ufffd" in out.stdout


# a later attempt that crashes, so that the run is failed for its own reason
_CRASH = 'echo "ERROR: Lost atoms: original 500 current 3 (x.cpp:1)" > log.liggghts; exit 1'


def _blow_up_then(tmp_path, then: str) -> str:
    """A fake that blows up on its first run (spheres thrown out, as at standard) and runs
    ``then`` on every later one, saying at which timestep each ran."""
    marker = tmp_path / "blew_up_once"
    return (f'grep "^timestep" in.repose >> {tmp_path}/steps.txt; '
            f'if [ -e {marker} ]; then {then}; fi; touch {marker}; '
            + _thermo_log("table", "       1    21084   0.0001   0.53", "    9181      954   15.07   0.54",
                          "Loop time of 1 on 1 procs for 9181 steps with 954 atoms",
                          "STRAWCAL phase=settled step=9181 vrms=0.5 top=0.12", "STRAWCAL phase=done step=9181"))


def test_a_blown_up_run_is_run_again_at_the_rescue_timestep_and_both_are_kept(fake_liggghts, tmp_path):
    fake_liggghts(_blow_up_then(tmp_path, _CRASH))
    r, out = _simulate(tmp_path, "--no-views", "--set", "fidelity.tiny.rescue_timestep_rayleigh_fraction=0.1")
    res = json.loads((out / "result.json").read_text())
    # the second attempt is the run: here it crashes, so the run is failed for its own reason
    assert r.exit_code == 3 and res["status"] == "failed" and "Lost atoms" in res["reason"], res["reason"]
    first, second = (float(line.split()[1]) for line in (tmp_path / "steps.txt").read_text().splitlines())
    assert second == pytest.approx(first / 2, rel=1e-3) and res["timestep_s"] == pytest.approx(second, rel=1e-3)
    kept = out / "blown_up"
    blown = res["rescue"]["blown_up"]
    assert res["rescue"]["timestep_rayleigh_fraction"] == 0.1 and blown["timestep_rayleigh_fraction"] == 0.2
    assert "20130 of 21084 spheres left the domain" in blown["reason"] and str(kept / "log.liggghts") in blown["reason"]
    assert blown["log_path"] == str(kept / "log.liggghts") and (kept / "log.liggghts").is_file()
    assert (kept / "in.repose").is_file() and not (kept / "result.json").exists()  # no reader counts it as a run
    attempt = json.loads((kept / "attempt.json").read_text())
    assert attempt["status"] == "unstable" and attempt["run_dir"] == str(kept) and attempt["run_id"] == res["run_id"]
    assert res["wall_time_s"] == pytest.approx(attempt["wall_time_s"] + (res["wall_time_s"] - blown["wall_time_s"]))
    # the run as asked for: its inputs name both fractions, the first one its timestep
    assert res["inputs"]["fidelity"]["timestep_rayleigh_fraction"] == 0.2
    assert res["inputs"]["fidelity"]["rescue_timestep_rayleigh_fraction"] == 0.1


def test_the_rescue_reruns_the_fill_at_its_step_too(fake_liggghts, tmp_path):
    # a fill at its own, longer step (the first attempt's deck steps twice) is rerun at the rescue's
    fake_liggghts(_blow_up_then(tmp_path, "true"))
    _simulate(tmp_path, "--no-views", "--set", "fidelity.tiny.rescue_timestep_rayleigh_fraction=0.1",
              "--set", "fidelity.tiny.fill_timestep_rayleigh_fraction=0.3")
    fill, first, rescue = (float(line.split()[1]) for line in (tmp_path / "steps.txt").read_text().splitlines())
    assert fill == pytest.approx(1.5 * first, rel=1e-3) and rescue == pytest.approx(first / 2, rel=1e-3)


def test_a_run_that_blows_up_at_both_timesteps_is_unstable_and_says_so(fake_liggghts, tmp_path):
    fake_liggghts(_blow_up_then(tmp_path, "true"))
    r, out = _simulate(tmp_path, "--no-views", "--set", "fidelity.tiny.rescue_timestep_rayleigh_fraction=0.05")
    res = json.loads((out / "result.json").read_text())
    assert r.exit_code == 3 and res["status"] == "unstable"
    assert res["reason"].startswith("blew up at 0.2 and again at the rescue's 0.05 of the Rayleigh time: 20130 of")
    assert len((tmp_path / "steps.txt").read_text().splitlines()) == 2  # one rescue, not more


def _blow_up_in_fill_then(tmp_path, then: str) -> str:
    """As `_blow_up_then`, but the first run blows up before its fill has settled."""
    marker = tmp_path / "blew_up_once"
    return (f'grep "^timestep" in.repose >> {tmp_path}/steps.txt; echo run >> {tmp_path}/steps.txt; '
            f'if [ -e {marker} ]; then {then}; fi; touch {marker}; '
            + _thermo_log("table", "       1    21084   0.0001   0.53", "    9181      954   15.07   0.54"))


def test_a_fill_that_blows_up_at_its_own_step_is_run_again_at_the_runs(fake_liggghts, tmp_path):
    # the fill at 0.3 of the Rayleigh time blows up before it settles: the run goes again at
    # tiny's own 0.2 throughout (one timestep line), the first attempt kept in blown_up_fill/
    fake_liggghts(_blow_up_in_fill_then(tmp_path, _CRASH))
    r, out = _simulate(tmp_path, "--no-views", "--set", "fidelity.tiny.fill_timestep_rayleigh_fraction=0.3")
    res = json.loads((out / "result.json").read_text())
    assert r.exit_code == 3 and res["status"] == "failed" and "Lost atoms" in res["reason"], res["reason"]
    first, second = (tmp_path / "steps.txt").read_text().split("run\n")[:2]
    (fill, step), (again,) = ([float(line.split()[1]) for line in a.splitlines()] for a in (first, second))
    assert fill == pytest.approx(1.5 * step, rel=1e-3) and again == pytest.approx(step, rel=1e-3)
    assert res["fill_timestep_s"] == pytest.approx(again, rel=1e-3)
    kept, rescue = out / "blown_up_fill", res["rescue"]
    assert rescue["timestep_rayleigh_fraction"] == 0.2 and rescue["fill_timestep_rayleigh_fraction"] == 0.0
    assert rescue["blown_up"]["fill_timestep_s"] == pytest.approx(fill, rel=1e-3)
    assert "20130 of 21084 spheres left the domain" in rescue["blown_up"]["reason"]
    assert (kept / "attempt.json").is_file() and not (kept / "result.json").exists() and not (out / "blown_up").exists()
    assert "blew up in its fill at 0.3 of the Rayleigh time" in r.output and "once more at 0.2 throughout" in r.output
    assert res["inputs"]["fidelity"]["fill_timestep_rayleigh_fraction"] == 0.3  # the run as asked for


def test_a_run_whose_fill_and_rerun_blow_up_goes_on_to_the_rescue(fake_liggghts, tmp_path):
    # three attempts: the fill at 0.3, the run's 0.2 throughout, the rescue's 0.1; each blown-up
    # attempt kept, the last record holding the one before it
    fake_liggghts(_blow_up_in_fill_then(tmp_path, "true"))
    r, out = _simulate(tmp_path, "--no-views", "--set", "fidelity.tiny.fill_timestep_rayleigh_fraction=0.3",
                       "--set", "fidelity.tiny.rescue_timestep_rayleigh_fraction=0.1")
    res = json.loads((out / "result.json").read_text())
    assert r.exit_code == 3 and res["status"] == "unstable"
    assert res["reason"].startswith("blew up at 0.2 and again at the rescue's 0.1 of the Rayleigh time: 20130 of")
    assert (tmp_path / "steps.txt").read_text().count("run") == 3
    blown = res["rescue"]["blown_up"]
    assert blown["timestep_rayleigh_fraction"] == 0.2 and blown["reason"].startswith(
        "blew up in its fill at 0.3 and again at the run's 0.2 of the Rayleigh time")
    assert blown["rescue"]["blown_up"]["log_path"] == str(out / "blown_up_fill" / "log.liggghts")
    assert (out / "blown_up" / "attempt.json").is_file() and (out / "blown_up_fill" / "attempt.json").is_file()
    assert not (out / "blown_up" / "blown_up_fill").exists()
    assert res["wall_time_s"] >= blown["wall_time_s"] >= blown["rescue"]["blown_up"]["wall_time_s"]


def test_a_shared_packings_lift_run_is_not_run_again_for_the_fill(fake_liggghts, tmp_path):
    # a lift run starts from its packing's restart file and fills nothing, so a blow-up before
    # its re-settle is not the fill's step: one attempt, no blown_up_fill/
    from strawcal.config import load_config
    from strawcal.deck import RESTART_NAME, RunSpec
    from strawcal.simulate import execute_run

    script = fake_liggghts(_blow_up_in_fill_then(tmp_path, "true"))
    config = load_config(overrides={"fidelity.tiny.fill_timestep_rayleigh_fraction": 0.3,
                                    "material.straw.density_mode": "particle"})
    packing, out = tmp_path / "packing", tmp_path / "run"
    packing.mkdir()
    out.mkdir()
    (packing / RESTART_NAME).write_text("restart")
    spec = RunSpec(parameters={}, seed=1, fidelity="tiny", phase="lift", packing_id="p1")
    result = execute_run(config, spec, "id1", "v", out, str(script), render_views=False, packing_dir=packing)
    assert result.status == "unstable" and result.rescue == {} and not (out / "blown_up_fill").exists()
    assert (tmp_path / "steps.txt").read_text().count("run") == 1


def test_a_blow_up_after_the_settled_fill_is_not_run_again_for_the_fill(fake_liggghts, tmp_path):
    # it blew up in the lift, at the run's own step: a rerun at that step would not help
    fake_liggghts(_blow_up_then(tmp_path, "true"))
    r, out = _simulate(tmp_path, "--no-views", "--set", "fidelity.tiny.fill_timestep_rayleigh_fraction=0.3")
    res = json.loads((out / "result.json").read_text())
    assert r.exit_code == 3 and res["status"] == "unstable" and res["rescue"] == {}
    assert not (out / "blown_up_fill").exists()


def test_without_a_rescue_a_blown_up_run_runs_once(fake_liggghts, tmp_path):
    fake_liggghts(_blow_up_then(tmp_path, "true"))
    r, out = _simulate(tmp_path, "--no-views")
    res = json.loads((out / "result.json").read_text())
    assert r.exit_code == 3 and res["status"] == "unstable" and res["rescue"] == {}
    assert len((tmp_path / "steps.txt").read_text().splitlines()) == 1 and not (out / "blown_up").exists()
