"""Faults: a fake `liggghts` that crashes, hangs or writes garbage; a missing binary."""

import json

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


def test_missing_liggghts_is_a_clear_error(monkeypatch, tmp_path):
    monkeypatch.setenv("STRAWCAL_LIGGGHTS", "/nonexistent/liggghts")
    r, out = _simulate(tmp_path)
    assert r.exit_code == 3
    assert "LIGGGHTS executable '/nonexistent/liggghts' was not found" in r.output
    assert "apt-get install -y liggghts" in r.output
    assert not out.exists()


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
