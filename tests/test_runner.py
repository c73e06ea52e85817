"""Faults: a fake `liggghts` that crashes, hangs or writes garbage; a missing binary."""

import json

from click.testing import CliRunner
from strawcal_cli.main import main


def _simulate(tmp_path, *extra):
    out = tmp_path / "run"
    r = CliRunner().invoke(main, ["simulate", "--fidelity", "tiny", "--out", str(out), *extra])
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
