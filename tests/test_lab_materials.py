"""Bench data (Tables 2, 3), hand-checked friction/restitution, the material database."""

import json
import math
import shutil
import sqlite3
import subprocess
import sys

import pytest
from click.testing import CliRunner
from strawcal_cli.main import main

from strawcal.errors import InputError
from strawcal.lab import analyse, set_toml_value
from strawcal.materials import PAPER_WHEAT_STRAW, MaterialDB
from strawcal.verdict import best_attempt, sequential_alpha


def _csv(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_table2_moisture_and_table3_density_with_the_copy_error(tmp_path):
    mc = _csv(tmp_path, "mc.csv", "moisture_percent\n" + "\n".join(map(str, PAPER_WHEAT_STRAW["moisture_percent"])))
    (s,) = analyse(mc)
    assert s.mean == pytest.approx(11.59, abs=0.005) and s.n == 10 and not s.outliers
    bd = _csv(tmp_path, "bd.csv", "density_kg_m3\n" + "\n".join(map(str, PAPER_WHEAT_STRAW["bulk_density_kg_m3"])))
    (s,) = analyse(bd)
    assert s.mean == pytest.approx(45.82, abs=0.005) and s.n == 9
    assert s.outliers == [pytest.approx({"line": 11, "value": 11.21, "modified_z": s.outliers[0]["modified_z"]})]
    assert s.mean_all == pytest.approx(42.36, abs=0.01)


def test_raw_masses_friction_and_restitution_by_hand(tmp_path):
    (m,) = analyse(_csv(tmp_path, "w.csv", "W1_g,W2_g,W3_g\n10,14,13.5\n10,15,14.4\n"))
    assert m.values == pytest.approx([12.5, 12.0])  # (14-13.5)/(14-10)*100, (15-14.4)/5*100
    (b,) = analyse(_csv(tmp_path, "b.csv", "m1_kg,m2_kg,V_l\n1.5,1.0,10\n"))
    assert b.mean == pytest.approx(50.0) and b.n == 1 and b.sd is None  # one trial has no sd
    r = CliRunner().invoke(main, ["lab", str(tmp_path / "b.csv")])
    assert r.exit_code == 0 and "50 kg/m3 (n = 1: no sd from a single trial)" in r.output, r.output
    r = CliRunner().invoke(main, ["lab", str(tmp_path / "b.csv"), "--json"])
    assert json.loads(r.stdout)[0]["sd"] is None  # the sentence goes to stderr
    fr = analyse(_csv(tmp_path, "f.csv", "angle_deg,pair,type\n45,straw-steel,static\n30,straw-straw,static\n"
                                         "10,straw-straw,rolling\n"))
    got = {s.quantity: s.mean for s in fr}
    assert got["static_friction_straw_steel"] == pytest.approx(1.0)
    assert got["static_friction_straw_straw"] == pytest.approx(math.tan(math.radians(30)))
    assert got["rolling_friction_straw_straw"] == pytest.approx(0.17633, abs=1e-5)
    (e,) = analyse(_csv(tmp_path, "e.csv", "trial,H1_mm,H2_mm,note\n1,250,22.5,\n2,250,22.5,ok\n"))
    assert e.mean == pytest.approx(0.3)


@pytest.mark.parametrize("text,msg", [
    ("W1_g,W2_g\n1,2\n", "missing column"),
    ("W1_g,W2_g,W3_g\n-1,2,1.5\n", "line 2: masses must not be negative"),
    ("H1_mm,H2_mm\n100,120\n", "line 2: the rebound height H2 cannot exceed the drop height H1"),
    ("angle_deg\n30\n95\n", "line 3: tilt angles must lie strictly between 0 and 90"),
    ("angle_deg\nabc\n", "line 2: 'abc' is not a number; give a number"),
    ("W1_g,W2_g,W3_g\n10,,18\n", "column 'W2_g' line 2: the cell is empty; give a number"),
    ("m1_kg,m2_kg,V_m3\n1,2,0.01\n", "m1 (full container) must exceed m2"),
    ("angle_deg,angel\n30,1\n", "column 'angel' is not read by a friction measurement"),
    ("moisture_percent,W1_g\n12,1\n", "columns W1_g, moisture_percent give the moisture two ways"),
    ("m1_kg,m2_kg,V_m3,V_l\n2,1,0.01,10\n", "columns V_l, V_m3 give the bulk_density two ways"),
])
def test_bad_rows(tmp_path, text, msg):
    with pytest.raises(InputError, match=msg.replace("(", r"\(").replace(")", r"\)")):
        analyse(_csv(tmp_path, "x.csv", text))


def test_lab_into_config_keeps_the_rest(tmp_path):
    cfg = tmp_path / "my.toml"
    r = CliRunner().invoke(main, ["config"])
    cfg.write_text(r.output)
    bd = _csv(tmp_path, "bd.csv", "density_kg_m3\n40\n41\n42\n")
    fr = _csv(tmp_path, "fr.csv", "angle_deg,pair,type\n26.565,straw-straw,static\n")
    for f in (bd, fr):
        r = CliRunner().invoke(main, ["lab", str(f), "--into", str(cfg)])
        assert r.exit_code == 0, r.output
    text = cfg.read_text()
    straw = text.split("[material.straw]")[1].split("[material.steel]")[0]
    # the bench measures the bulk density: it goes to the bulk-matched target, not the particles
    assert "\nbulk_density_kg_m3 = 41\n" in straw and "poisson_ratio = 0.3" in straw
    from strawcal.config import load_config
    c = load_config(cfg)
    assert c.straw.bulk_density_kg_m3 == 41.0 and c.straw.density_kg_m3 == 45.82
    assert c.space.factor("B").default == pytest.approx(0.5, abs=1e-4)
    assert "# strawcal default configuration" in text  # comments kept
    assert set_toml_value("[a]\nx = 1  # keep\n", "a", "x", 2.0) == "[a]\nx = 2  # keep\n"


def test_database_seed_add_export_and_round_trip_in_liggghts(tmp_path, liggghts):
    db = tmp_path / "m.sqlite"
    mdb = MaterialDB(db)
    assert "wheat_straw" in mdb.names()
    assert mdb.show("wheat_straw")["bench"]["static_friction"]["straw-steel"] == 0.47
    camp = _fake_campaign(tmp_path)
    sid = mdb.add_from_campaign(camp, "wheat_straw")
    shown = mdb.show("wheat_straw")["parameter_sets"][0]
    assert shown["id"] == sid and shown["provenance"]["verified_mean_deg"] == 42.1
    assert shown["provenance"]["liggghts_version"].startswith("LIGGGHTS")
    assert "sjkr" in shown["provenance"]["conversion"]
    assert shown["provenance"]["particles"]["curvature_deg"] == 60.0  # the verified runs' straw
    inc = mdb.export("wheat_straw", "liggghts")
    assert "cohesionEnergyDensity peratomtypepair 2" in inc
    assert json.loads(mdb.export("wheat_straw", "json"))["parameters"]["jkr_surface_energy"] == 0.03
    assert mdb.export("wheat_straw", "csv").startswith("parameter,value\n")
    (tmp_path / "material.in").write_text(inc)
    (tmp_path / "in.check").write_text(
        "atom_style sphere\natom_modify map array\nboundary f f f\nnewton off\ncommunicate single vel yes\n"
        "units si\nregion d block -0.05 0.05 -0.05 0.05 0 0.1 units box\ncreate_box 2 d\n"
        "neighbor 0.002 bin\ninclude material.in\n"
        "pair_style gran model hertz tangential history cohesion sjkr rolling_friction epsd2\npair_coeff * *\n"
        "timestep 1e-5\nfix g all gravity 9.81 vector 0 0 -1\n"
        "fix w all wall/gran model hertz tangential history cohesion sjkr rolling_friction epsd2 primitive type 2 zplane 0\n"
        "fix pts all particletemplate/sphere 15485863 atom_type 1 density constant 45.82 radius constant 0.002\n"
        "fix pdd all particledistribution/discrete 15485867 1 pts 1.0\n"
        "region ins block -0.02 0.02 -0.02 0.02 0.01 0.05 units box\n"
        "fix ins all insert/pack seed 32452843 distributiontemplate pdd insert_every once overlapcheck yes "
        "region ins particles_in_region 50\nfix i all nve/sphere\nrun 500\n")
    r = subprocess.run([liggghts, "-in", "in.check", "-log", "log.check"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout[-2000:]
    assert "ERROR" not in (tmp_path / "log.check").read_text()


def _fake_campaign(tmp_path, verdict="consistent"):
    camp = tmp_path / "camp"
    run = camp / "runs" / "abc"
    run.mkdir(parents=True)
    params = {"restitution_straw_straw": 0.29, "static_friction_straw_straw": 0.52,
              "rolling_friction_straw_straw": 0.17, "restitution_straw_steel": 0.475,
              "static_friction_straw_steel": 0.46, "rolling_friction_straw_steel": 0.19,
              "jkr_surface_energy": 0.03}
    (run / "result.json").write_text(json.dumps({
        "status": "ok", "parameters": params, "fidelity": "quick", "angle_method": "image",
        "liggghts_version": "LIGGGHTS-PUBLIC 3.8.0", "cohesion": {"text": "sjkr pull-off", "similarity_scale": 0.7},
        "inputs": {"particles": {"model": "straw", "curvature_deg": 60.0}}}))
    from strawcal.stages.artifacts import RunStatus, VerifyRun, VerifySummary
    (camp / "verify").mkdir()
    VerifySummary(source=str(camp / "ccd"), model="rsm", parameters={"jkr_surface_energy": 0.03},
                  seeds=[1], target_angle_deg=42.3, predicted_angle_deg=42.3,
                  runs=[VerifyRun(1, RunStatus.OK, 42.1, "", str(run))], n_ok=1, mean_angle_deg=42.1,
                  sd_angle_deg=0.5, relative_error_percent=0.47, verdict=verdict).write(camp / "verify")
    return camp


def test_a_rejected_verification_is_not_stored_as_a_calibration(tmp_path):
    db = tmp_path / "m.sqlite"
    r = CliRunner().invoke(main, ["materials", "add", "--from-campaign", str(_fake_campaign(tmp_path, "rejected")),
                                  "--db", str(db)])
    assert r.exit_code == 2, r.output
    assert "the verification rejected this parameter set (42.10 deg over 1 seeds" in r.output
    assert "not stored" in r.output and "Traceback" not in r.output
    assert MaterialDB(db).show("wheat_straw")["parameter_sets"] == []


def test_a_bo_calibration_is_stored_with_its_runs_and_intervals(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    camp, db = tmp_path / "sb", str(tmp_path / "m.sqlite")
    r = CliRunner().invoke(main, ["calibrate", "--backend", "python:strawcal.standin:paper_response",
                                  "--name", str(camp), "--budget", "20", "--quiet"])
    bo = json.loads((camp / "bo" / "summary.json").read_text())
    # the stand-in at 0.25 deg of noise ends verified or consistent; which one turns on the last
    # bits of the GP fit, which differ from machine to machine (CPU, BLAS, library versions), so either
    # is a calibration to store
    verdict = bo["verification"]["verdict"]
    assert verdict in ("verified", "consistent"), r.output
    # of several sets the summary stands by the best, not the last: a set cut short by the end
    # of the budget once displaced an earlier consistent one, and this test failed on it
    assert bo["verification"] == best_attempt(bo["attempts"], bo["target_angle_deg"])
    # each set's equivalence at its level in the search (5 %/(j (j + 1))), and the sentences say so
    assert [a["equivalence"]["tost_alpha"] for a in bo["attempts"]] == [
        sequential_alpha(j) for j in range(1, len(bo["attempts"]) + 1)]
    assert "equivalence tested at 2.5 % (set 1 of a search, 5 %/(1 x 2))" in r.output
    assert (f"the best of {len(bo['attempts'])} verification sets" in r.output) == (len(bo["attempts"]) > 1)
    r = CliRunner().invoke(main, ["materials", "add", "--from-campaign", str(camp), "--db", db])
    assert r.exit_code == 0, r.output
    (s,) = MaterialDB(db).show("wheat_straw")["parameter_sets"]
    prov = s["provenance"]
    assert prov["stage"] == "bo" and prov["verdict"] == verdict and prov["model"] == "GP"
    assert prov["n_seeds"] == bo["verification"]["n_ok"] and prov["ci95_deg"] == bo["verification"]["ci95_deg"]
    assert prov["parameter_intervals"] == bo["parameter_intervals"] and prov["fidelity"] == "quick"
    # the full parameter set of a verification run: the calibrated factors and the rest
    assert len(s["parameters"]) == 7
    assert all(s["parameters"][k] == pytest.approx(x) for k, x in bo["verification"]["parameters"].items())
    # a campaign with two verifications asks which one
    shutil.copytree(_fake_campaign(tmp_path) / "verify", camp / "verify")
    r = CliRunner().invoke(main, ["materials", "add", "--from-campaign", str(camp), "--db", db])
    assert r.exit_code == 2 and "holds verifications of verify, bo; name the one to store with --stage" in r.output
    r = CliRunner().invoke(main, ["materials", "add", "--from-campaign", str(camp), "--stage", "verify", "--db", db])
    assert r.exit_code == 0, r.output
    assert [p["provenance"]["stage"] for p in MaterialDB(db).show("wheat_straw")["parameter_sets"]] == ["bo", "verify"]
    r = CliRunner().invoke(main, ["materials", "add", "--from-campaign", str(camp), "--stage", "mfbo", "--db", db])
    assert r.exit_code == 2 and "has no mfbo/summary.json: run strawcal calibrate --method mfbo first" in r.output


def test_bad_databases_change_nothing(tmp_path):
    junk = tmp_path / "junk.sqlite"
    junk.write_text("this is not sqlite at all")
    r = CliRunner().invoke(main, ["materials", "list", "--db", str(junk)])
    assert r.exit_code == 2 and "is not an SQLite database" in r.output
    assert junk.read_text() == "this is not sqlite at all"
    db = tmp_path / "m.sqlite"
    MaterialDB(db).close()
    holder = sqlite3.connect(db)
    holder.execute("BEGIN EXCLUSIVE")
    try:
        r = subprocess.run([sys.executable, "-m", "strawcal_cli.main", "materials", "add", "--from-campaign",
                            str(_fake_campaign(tmp_path)), "--db", str(db)], capture_output=True, text=True)
    finally:
        holder.rollback()
        holder.close()
    assert r.returncode == 2 and "locked by another process" in r.stderr
    assert MaterialDB(db).show("wheat_straw")["parameter_sets"] == []
    r = CliRunner().invoke(main, ["materials", "show", "nope", "--db", str(db)])
    assert r.exit_code == 2 and "no material 'nope'" in r.output
