"""Every command against a table of bad inputs: the exit code, the message, no traceback,
and nothing half-written. Cheap cases only: nothing here starts LIGGGHTS."""

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from strawcal_cli.main import main

PAPER = Path(__file__).resolve().parents[1] / "src" / "strawcal" / "data" / "paper"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Bad (and a few good) input files, made once."""
    d = tmp_path_factory.mktemp("bad")
    t6 = pd.read_csv(PAPER / "table6_pb.csv")
    t6.rename(columns={"G": "jkr_surface_enrgy"}).to_csv(d / "misnamed.csv", index=False)
    t6.assign(rolling_friction_straw_straw=t6["C"]).to_csv(d / "repeated.csv", index=False)
    (d / "header.csv").write_text("run,A,B,C,D,E,F,G,angle\n")
    t6.assign(A=t6["A"] * 2).to_csv(d / "beyond.csv", index=False)
    t6.iloc[:6].to_csv(d / "short.csv", index=False)
    t6.astype({"A": float}).assign(A=[0.5] + list(t6["A"][1:])).to_csv(d / "half.csv", index=False)
    t6.assign(angle=[147.62] + list(t6["angle"][1:])).to_csv(d / "obtuse.csv", index=False)
    t6.assign(angle=[np.inf] + list(t6["angle"][1:])).to_csv(d / "inf.csv", index=False)
    (d / "binary.csv").write_bytes(bytes(range(256)) * 4)
    t10 = pd.read_csv(PAPER / "table10_ccd.csv")
    t10.assign(Cc=t10["Cc"] * 2).to_csv(d / "ccd_beyond.csv", index=False)
    t10.assign(partly_standing=["maybe"] + ["False"] * (len(t10) - 1)).to_csv(d / "flag.csv", index=False)
    (d / "invalid.toml").write_text("[campaign\nname = 1\n")
    (d / "outside.toml").write_text("[parameters.jkr_surface_energy]\ndefault = 0.5\n")
    (d / "cycle_a.toml").write_text('base = "cycle_b.toml"\n')
    (d / "cycle_b.toml").write_text('base = "cycle_a.toml"\n')
    (d / "base_num.toml").write_text("base = 5\n")
    (d / "notamodel.pt").write_text("not a torch file")
    (d / "text.csv").write_text("C,E,G\na,b,c\n")
    (d / "twice.csv").write_text("C,E,G,rolling_friction_straw_straw\n0.2,0.5,0.03,0.2\n")
    (d / "twice_g.csv").write_text("C,E,G,G\n0.2,0.5,0.03,0.04\n")
    (d / "fr.csv").write_text("angle_deg,pair,type\n80,straw-straw,static\n")  # tan 80 = 5.7 > 0.62
    # a column named twice: pandas reads the second as 'angle.1', a name nobody wrote
    t6.assign(angle2=t6["angle"]).rename(columns={"angle2": "angle"}).to_csv(d / "two_angles.csv", index=False)
    (d / "fr_twice.csv").write_text("angle_deg, angle_deg\n30,31\n")
    (d / "part.toml").write_text("[campaign]\nname = \"part\"\n")
    (d / "broken.toml").write_text("[campaign\n")
    (d / "short.toml").write_text('[particles]\nclasses = [{name = "fines", mass_percent = 100, '
                                  'mean_length_mm = 1, hollow_fraction = 0}]\n')  # a 2-sphere chain is 6.1 mm
    import cv2
    cv2.imwrite(str(d / "tiny.png"), np.full((8, 8), 200, np.uint8))
    pile = np.full((120, 200), 230, np.uint8)
    for row in range(40, 110):
        half = int((row - 40) * 1.2)
        pile[row, 100 - half:100 + half] = 40
    cv2.imwrite(str(d / "pile.png"), pile)
    shutil.copy(d / "pile.png", d / "pile_copy.png")
    (d / "other").mkdir()
    cv2.imwrite(str(d / "other" / "pile.png"), pile[:, ::-1].copy() // 2 + 20)
    cv2.imwrite(str(d / "uniform.png"), np.full((120, 200), 200, np.uint8))
    (d / "emptydir").mkdir()
    (d / "corrupt").mkdir()
    (d / "corrupt" / "summary.json").write_text("{not json")
    (d / "oldschema").mkdir()
    (d / "oldschema" / "summary.json").write_text(json.dumps({"stage": "ccd", "optimum": {}}))
    from strawcal.config import load_config
    from strawcal.stages.psobp import run_pso_bp
    run_pso_bp(load_config(), d / "p", responses=PAPER / "table10_ccd.csv", factors=["C", "E", "G"])
    camp = d / "camp_broken"
    (camp / "verify").mkdir(parents=True)
    (camp / "verify" / "summary.json").write_text("[1, 2")
    return d


CASES = [
    # (args, exit code, message fragment); {d} is the folder of the files above
    (["simulate", "--fidelity", "nope"], 2, "unknown fidelity 'nope'"),
    # an empty value is refused, never taken for the default (`--responses ''` simulated)
    (["simulate", "--out", ""], 2, "--out is given an empty value; give one, or leave the option out"),
    (["run-pb", "--responses", "", "--out", "{d}/out9"], 2, "--responses is given an empty value"),
    (["calibrate", "--factors", " ", "--name", "c1"], 2, "--factors is given an empty value"),
    (["campaign", "--executor", "dask", "--scheduler", "", "--name", "c2"], 2,
     "--scheduler is given an empty value"),
    (["measure", ""], 2, "IMAGE... is given an empty value; name a real one"),
    (["materials", "list", "--db", ""], 2, "--db is given an empty value"),
    (["materials", "add", "--from-campaign", "{d}/emptydir", "--name", ""], 2, "--name is given an empty value"),
    (["simulate", "--set", "G=abc"], 2, "not a finite number"),
    (["simulate", "--config", "{d}/missing.toml"], 2, "does not exist"),
    (["simulate", "--config", "{d}/invalid.toml"], 2, "is not valid TOML"),
    (["simulate", "--config", "{d}/outside.toml"], 2, "lies outside its design range [0.01, 0.2]"),
    (["simulate", "--config", "{d}/cycle_a.toml"], 2, "makes a cycle of configs"),
    (["simulate", "--config", "{d}/short.toml"], 2, "is 6.1 mm, more than twice as long"),
    (["simulate", "--config", "{d}/base_num.toml"], 2, 'must be "embedded", "none" or the path'),
    (["config", "--config", "{d}/invalid.toml"], 2, "is not valid TOML"),
    (["measure", "{d}/missing.png"], 2, "does not exist"),
    (["measure", "{d}/tiny.png"], 4, "needs at least 16x16 px"),
    (["measure", "{d}/pile.png", "--overlay", "{d}/nodir/o.png"], 2, "does not exist"),
    (["measure", "{d}/pile.png", "--roi", "1,2"], 2, "four whole numbers"),
    (["measure", "{d}/pile.png", "--band", "x"], 2, "two fractions"),
    (["measure", "{d}/pile.png", "--band", "0.1,0.9", "--config", "{d}/part.toml"], 2, "give the band once"),
    (["measure", "{d}/pile.png", "--set", "campaign.flank_band_low=0.8"], 2,
     "campaign.flank_band_low = 0.8 must lie below campaign.flank_band_high = 0.8"),
    (["measure", "{d}/pile.png", "--mm-per-px", "1", "--reference-mm", "9"], 2, "not both"),
    (["measure", "{d}/pile.png", "--mm-per-px", "nan"], 2, "--mm-per-px nan must be a positive finite"),
    # a bad scale is named before the image is judged, which would hide it
    (["measure", "{d}/uniform.png", "--mm-per-px", "-1"], 2, "--mm-per-px -1.0 must be a positive finite"),
    (["measure", "{d}/tiny.png", "--reference-mm", "0"], 2, "--reference-mm 0.0 must be a positive finite"),
    (["measure", "{d}/pile.png", "{d}/pile_copy.png"], 2, "pile_copy.png is the same photo as"),
    (["measure", "{d}/pile.png", "{d}/uniform.png"], 4, "uniform.png: the image is (nearly) uniform"),
    (["measure", "{d}/pile.png", "{d}/other/pile.png", "--overlay", "{d}/emptydir"], 2,
     "would both write pile_overlay.png"),
    (["run-pb", "--responses", "{d}/misnamed.csv", "--out", "{d}/out1"], 2,
     "column 'jkr_surface_enrgy' matches no factor (did you mean 'jkr_surface_energy'?)"),
    (["run-pb", "--responses", "{d}/repeated.csv", "--out", "{d}/out2"], 2,
     "columns 'C' and 'rolling_friction_straw_straw' both give"),
    (["run-pb", "--responses", "{d}/header.csv", "--out", "{d}/out3"], 2, "has a header but no rows"),
    (["run-pb", "--responses", "{d}/binary.csv", "--out", "{d}/out4"], 2, ""),
    (["run-pb", "--responses", "{d}/inf.csv", "--coded", "--out", "{d}/out5"], 2, "the angle is infinite on line 2"),
    (["run-pb", "--responses", "{d}/short.csv", "--coded", "--out", "{d}/out_short"], 5,
     "needs at least 9 runs with an angle, but the data hold 6"),  # and leaves no out_short.failed
    (["run-pb", "--responses", "{d}/half.csv", "--coded", "--out", "{d}/out_half"], 2,
     "line 2: A sits at coded level 0.5; a screening design runs each factor at its low (-1) or high"),
    (["run-pb", "--responses", "{d}/obtuse.csv", "--coded", "--out", "{d}/out_obtuse"], 2,
     "the angle 147.62 on line 2 is not an angle of repose"),
    (["run-pb", "--responses", "{d}/beyond.csv", "--coded", "--out", "{d}/out6"], 2, "lies outside +-1"),
    (["run-pb", "--responses", str(PAPER / "table6_pb.csv"), "--coded", "--alpha", "1.5", "--out", "{d}/out7"],
     2, "must lie in (0, 1)"),
    (["run-pb", "--responses", str(PAPER / "table6_pb.csv"), "--coded", "--jobs", "2", "--out", "{d}/out8"],
     2, "--jobs only apply when simulating"),
    (["run-pb", "--responses", str(PAPER / "table6_pb.csv"), "--coded", "--out", "/dev/null/x"], 2, ""),
    (["run-pb", "--set", "G=0.1"], 2, "makes no sense here"),
    (["run-pb", "--replicates", "two", "--backend", "python:strawcal.standin:paper_response", "--name",
      "{d}/c7"], 2, "must be a whole number 1-100 or 'auto'"),
    (["run-pb", "--responses", str(PAPER / "table6_pb.csv"), "--coded", "--replicates", "2", "--out", "{d}/out13"],
     2, "applies to simulated designs"),
    (["campaign", "--method", "bo", "--replicates", "2", "--backend", "python:strawcal.standin:paper_response",
      "--name", "{d}/c8"], 2, "applies to the classic chain"),
    (["simulate", "--set", "campaign.target_sd_deg=1.5"], 2, "go together"),
    (["steepest", "--responses", str(PAPER / "table8_steepest_ascent.csv"), "--steps", "1"], 2,
     "Invalid value for '--steps'"),
    (["steepest", "--backend", "python:strawcal.standin:paper_response", "--name", "{d}/c1"], 5,
     "no factors to follow"),
    (["steepest", "--from", "{d}/corrupt", "--backend", "python:strawcal.standin:paper_response",
      "--name", "{d}/c2"], 2, "cannot be read as a summary"),
    (["ccd", "--responses", str(PAPER / "table10_ccd.csv"), "--coded", "--factors", "C,E,G",
      "--target", "nan", "--out", "{d}/out9"], 2, "must be an angle of repose in degrees, from 1 to 89"),
    (["ccd", "--responses", "{d}/flag.csv", "--coded", "--factors", "C,E,G", "--out", "{d}/outflag"],
     2, "partly_standing on line 2 is 'maybe'; write True or False"),
    (["ccd", "--responses", "{d}/ccd_beyond.csv", "--coded", "--factors", "C,E,G", "--out", "{d}/out10"],
     2, "lies outside +-1.732"),
    (["ccd", "--responses", str(PAPER / "table10_ccd.csv"), "--region", "axial"], 2, "Invalid value"),
    (["ccd", "--scheduler", "tcp://x:1", "--factors", "C,E"], 2, "needs --executor dask"),
    (["campaign", "--name", "{d}/c15", "--out", "{d}/c16", "--backend", "python:strawcal.standin:paper_response"],
     2, "both name the campaign folder; give one of them"),
    (["run-pb", "--executor", "dask", "--scheduler", "notanaddress", "--backend",
      "python:strawcal.standin:paper_response", "--name", "{d}/c14"], 2,
     "--scheduler notanaddress: no Dask scheduler to connect to"),
    (["pso-bp", "--hidden", "0", "--responses", str(PAPER / "table10_ccd.csv")], 2, "layer sizes 1-256"),
    (["pso-bp", "--seed", "-1", "--responses", str(PAPER / "table10_ccd.csv"), "--coded"], 2,
     "Invalid value for '--seed': -1 is not in the range 0<=x<=2147483647"),
    (["pso-bp", "--responses", str(PAPER / "table10_ccd.csv"), "--factors", "C,E,G", "--target", "inf",
      "--out", "{d}/out11"], 2, "must be an angle of repose in degrees, from 1 to 89"),
    (["pso-bp", "--responses", str(PAPER / "table10_ccd.csv"), "--factors", "C,C", "--out", "{d}/out12"],
     2, "names a factor twice"),
    (["predict", "{d}/notamodel.pt", "G=1"], 2, "is not a strawcal PSO-BP model file"),
    (["predict", "{d}/missing.pt", "G=1"], 2, "does not exist"),
    (["predict", "{d}/p/model.pt", "--csv", "{d}/missing.csv"], 2, "not a readable CSV"),
    (["predict", "{d}/p/model.pt", "--csv", "{d}/text.csv"], 2, "line 2 holds a value that is not a finite number"),
    (["predict", "{d}/p/model.pt", "Q=1", "C=1", "E=1", "G=1"], 2, "'Q' is not an input of this model"),
    (["predict", "{d}/p/model.pt", "C=x", "E=1", "G=1"], 2, "every input must be a finite number"),
    (["predict", "{d}/p/model.pt", "C=0.2", "E=0.5", "G=0.03", "G=0.04"], 2,
     "jkr_surface_energy is already given (0.03)"),
    (["predict", "{d}/p/model.pt", "--csv", "{d}/twice.csv"], 2, "is given twice, as C and by its name"),
    (["simulate", "--set", "G=0.03", "--set", "jkr_surface_energy=0.04"], 2,
     "jkr_surface_energy is already set (--set G=0.03)"),
    (["simulate", "--set", "campaign.seed=1", "--set", "campaign.seed=2"], 2, "campaign.seed is already set"),
    (["steepest", "--from", "{d}/nothere", "--factors", "C,E,G", "--backend",
      "python:strawcal.standin:paper_response", "--name", "{d}/c12"], 2, "--from {d}/nothere: no summary.json there"),
    (["ccd", "--from", "{d}/emptydir", "--factors", "C,E,G", "--backend",
      "python:strawcal.standin:paper_response", "--name", "{d}/c13"], 2, "point --from at the output folder of `strawcal steepest`"),
    (["config", "--set", 'campaign.bo_factors="C,C"'], 2, "campaign.bo_factors = 'C,C' names a factor twice"),
    (["config", "--set", 'slurm.walltime="99:99:99"'], 2, "minutes and seconds below 60"),
    (["config", "--set", 'slurm.walltime="0-00:00:00"'], 2, "not all zero"),
    (["verify", "--at", "G=0.05", "--at", "G=0.06"], 2, "--at G=0.06: jkr_surface_energy is already set"),
    # a single-valued option given twice: click kept the last and dropped the first unsaid
    (["ccd", "--factors", "C,E,G", "--factors", "C,E"], 2, "--factors given more than once"),
    (["simulate", "--fidelity", "tiny", "--fidelity=quick"], 2, "--fidelity given more than once"),
    (["run-pb", "--coded", "--coded", "--responses", "{d}/header.csv"], 2, "--coded given more than once"),
    (["materials", "list", "--db", "{d}/a.sqlite", "--db", "{d}/b.sqlite"], 2, "--db given more than once"),
    (["verify", "--from", "{d}/emptydir", "--name", "{d}/c3"], 2, "results not found"),
    (["verify", "--from", "{d}/oldschema", "--name", "{d}/c4"], 2, "written by another strawcal version"),
    (["verify", "--responses", "x.csv"], 2, "No such option '--responses'"),
    (["verify", "--at", "G=0.05", "--from", "{d}/ccd"], 2, "give one of them"),
    (["verify", "--at", "apparatus.lift_speed_m_s=0.1"], 2, "give config keys with --set"),
    (["verify", "--at", "G"], 2, "--at 'G' must look like NAME=VALUE"),
    (["verify", "--at", "G=99", "--backend", "python:strawcal.standin:paper_response", "--name", "{d}/c9"],
     2, "jkr_surface_energy = 99 is outside the admissible range"),
    (["calibrate", "--coded"], 2, "No such option '--coded'"),
    (["calibrate", "--target", "nan", "--backend", "python:strawcal.standin:paper_response",
      "--name", "{d}/c5"], 2, "must be an angle of repose in degrees, from 1 to 89"),
    (["calibrate", "--target", "-5", "--backend", "python:strawcal.standin:paper_response",
      "--name", "{d}/c11"], 2, "--target -5.0 must be an angle of repose in degrees, from 1 to 89"),
    (["calibrate", "--tolerance-percent", "-1", "--backend", "python:strawcal.standin:paper_response",
      "--name", "{d}/c6"], 2, "--tolerance-percent -1.0 must lie in (0, 50] % of the target"),
    (["calibrate", "--method", "mfbo", "--fidelities", "standard,quick", "--backend",
      "python:strawcal.standin:paper_response", "--name", "{d}/c10"], 2, "name the cheap one first: quick,standard"),
    (["calibrate", "--method", "mfbo", "--fidelities", "quick,standard", "--ci-half-width", "0", "--backend",
      "python:strawcal.standin:paper_response", "--name", "{d}/c11"], 2, "--ci-half-width 0.0 must be a positive"),
    (["calibrate", "--budget", "5", "--backend", "python:strawcal.standin:paper_response",
      "--name", "{d}/c13"], 2, "the initial design needs 6 and one verification 3; give --budget 9 or more"),
    (["calibrate", "--method", "mfbo", "--fidelities", "quick,standard", "--costs", "quick=1,standard=38",
      "--budget", "100", "--factors", "G", "--backend", "python:strawcal.standin:paper_response",
      "--name", "{d}/c14"], 2, "(4 quick runs and 3 standard runs, cost 118) and the smallest verification "
     "(2 standard runs, cost 76); give --budget 194 or more"),
    (["calibrate", "--method", "mfbo", "--fidelities", "quick,standard", "--tolerance-percent", "0",
      "--backend", "python:strawcal.standin:paper_response", "--name", "{d}/c12"], 2,
     "--tolerance-percent 0.0 must lie in (0, 50]"),
    # checked before the verification's runs, not after them (it ran every seed, then refused)
    (["verify", "--at", "G=0.05", "--tolerance-percent", "-1", "--backend",
      "python:strawcal.standin:paper_response", "--name", "{d}/c17"], 2, "--tolerance-percent -1.0 must lie in"),
    # the rule of campaign.tolerance_percent: calibrate took 60 % where verify refused it
    (["calibrate", "--tolerance-percent", "60", "--backend", "python:strawcal.standin:paper_response",
      "--name", "{d}/c18"], 2, "--tolerance-percent 60.0 must lie in (0, 50] % of the target, e.g. 1"),
    (["report", "--out", "{d}/nocampaign"], 2, "no campaign at"),
    (["report", "--out", "{d}/p"], 2, "holds no stage folder of a campaign"),  # a stage's folder
    (["status", "--name", "x", "--out", "{d}/p"], 2, "both name the campaign folder; give one of them"),
    (["status", "--out", "{d}/nocampaign"], 2, "no campaign folder"),
    (["config", "--set", "fidelity.quick.vtk=all"], 2, "choose one of 'off', 'states', 'series'"),
    (["config", "--set", "fidelity.tiny.frame_interval_s=0"], 2, "it must be >= 0.001 s"),
    (["config", "--set", "fidelity.standard.rest_checkpoints_s=[8.9, 2]"], 2, "in ascending order"),
    (["config", "--set", "fidelity.standard.rest_checkpoints_s=2"], 2, "must be a list of at most 8 times"),
    (["config", "--set", "fidelity.standard.rescue_timestep_rayleigh_fraction=0.15"], 2,
     "rescue_timestep_rayleigh_fraction = 0.15 must be 0 (no rescue) or from 0.01 up to below "
     "timestep_rayleigh_fraction = 0.15"),
    (["config", "--set", "fidelity.tiny.rescue_timestep_rayleigh_fraction=0.001"], 2, "Lower it, or set 0"),
    (["config", "--set", "fidelity.standard.fill_timestep_rayleigh_fraction=0.1"], 2,
     "fill_timestep_rayleigh_fraction = 0.1 must be 0 (the run's step throughout) or from "
     "timestep_rayleigh_fraction = 0.15 up to 0.4"),
    (["config", "--set", "fidelity.tiny.fill_timestep_rayleigh_fraction=0.5"], 2, "fill_timestep_rayleigh_fraction"),
    (["status", "--watch", "5", "--json"], 2, "--watch and --json do not mix"),
    (["status", "--watch", "0"], 2, "Invalid value for '--watch'"),
    (["lab", "{d}/fr.csv", "--into", "{d}/missing.toml"], 2, "no such config file"),
    (["lab", "{d}/fr_twice.csv"], 2, "column 'angle_deg' is given twice (columns 1 and 2); keep one"),
    (["run-pb", "--responses", "{d}/two_angles.csv", "--out", "{d}/out10"], 2,
     "column 'angle' is given twice (columns 9 and 10)"),
    (["predict", "{d}/p/model.pt", "--csv", "{d}/twice_g.csv"], 2, "--csv {d}/twice_g.csv: column 'G' is given twice"),
    (["lab", "{d}/fr.csv", "--into", "{d}/part.toml"], 2,
     "the measured values would make an invalid config, so nothing was written"),
    (["lab", "{d}/fr.csv", "--into", "{d}/broken.toml"], 2,  # named, not its check copy
     "--into {d}/broken.toml is not a valid config as it stands, so nothing was written: "
     "{d}/broken.toml is not valid TOML"),
    (["materials", "list", "--db", "{d}/nodir/m.sqlite"], 2, "does not exist"),
    (["materials", "list", "--db", "{d}/emptydir"], 2, "is a directory"),
    (["materials", "show", "wheat_straw", "--db", "{d}/none.sqlite"], 2, "no material database"),
    (["materials", "add", "--from-campaign", "{d}/camp_broken", "--db", "{d}/m.sqlite"], 2,
     "cannot be read as a summary"),
    (["materials", "add", "--from-campaign", "{d}/emptydir", "--db", "{d}/m2.sqlite"], 2,
     "has no verification"),
]


@pytest.mark.parametrize("args,code,fragment", CASES, ids=[" ".join(c[0][:3]) for c in CASES])
def test_bad_input_gives_a_message_and_an_exit_code(files, args, code, fragment, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    before = (files / "part.toml").read_text()
    argv = [a.replace("{d}", str(files)) for a in args]
    r = CliRunner().invoke(main, argv)
    out = r.output
    assert r.exit_code == code, out
    assert fragment.replace("{d}", str(files)) in out, out
    assert "Traceback" not in out and not isinstance(r.exception, AssertionError | TypeError | KeyError)
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    assert (files / "part.toml").read_text() == before  # a refused --into writes nothing
    # nothing is left behind: no stage folder, no empty .failed one, no campaign folder
    left = [p.name for p in files.iterdir() if re.fullmatch(r"\.?(out\w+|c\d+)(\.failed|\.partial)?", p.name)]
    assert not left and not any(tmp_path.iterdir()), (left, list(tmp_path.iterdir()))
    assert not any((files / "emptydir").iterdir())  # nor an overlay
    assert not list(files.glob("*.sqlite"))  # nor a new material database


def test_a_config_holds_only_what_it_changes_and_config_prints_the_resolved_one(tmp_path):
    import tomllib

    from strawcal.config import load_config
    part = tmp_path / "part.toml"
    part.write_text('[parameters.jkr_surface_energy]\nhigh = 0.11\n\n[campaign]\nname = "mine"\n')
    cfg = load_config(part)
    assert cfg.space.factor("G").high == 0.11 and cfg.space.factor("G").low == 0.01
    assert cfg.campaign.name == "mine" and cfg.apparatus.cylinder_inner_diameter_mm == 90
    child = tmp_path / "child.toml"
    child.write_text('base = "part.toml"\n[campaign]\ntarget_angle_deg = 40.0\n')
    c2 = load_config(child)
    assert c2.campaign.name == "mine" and c2.campaign.target_angle_deg == 40.0
    assert "child.toml (on " in c2.source and "part.toml" in c2.source
    r = CliRunner().invoke(main, ["config", "--config", str(child), "--set", "campaign.seed=7"])
    assert r.exit_code == 0, r.output
    doc = tomllib.loads(r.output)
    assert doc["campaign"]["name"] == "mine" and doc["campaign"]["seed"] == 7
    assert doc["parameters"]["jkr_surface_energy"]["high"] == 0.11
    # the printed result is itself a complete config that loads to the same values
    full = tmp_path / "full.toml"
    full.write_text('base = "none"\n' + r.output)
    assert load_config(full).document == load_config(child, {"campaign.seed": 7}).document
    # a standalone file (base = "none") must hold every section
    lone = tmp_path / "lone.toml"
    lone.write_text('base = "none"\n[campaign]\nname = "x"\n')
    r = CliRunner().invoke(main, ["simulate", "--config", str(lone)])
    assert r.exit_code == 2 and "missing section [apparatus]" in r.output


def test_every_accepted_option_is_read(tmp_path, monkeypatch):
    """With STRAWCAL_CHECK_OPTIONS a command fails when it accepted an option it never read
    (how `steepest --coded` used to be ignored). Each command runs once with every option."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("STRAWCAL_CHECK_OPTIONS", "1")
    standin = "python:strawcal.standin:paper_response"
    t8 = pd.read_csv(PAPER / "table8_steepest_ascent.csv")
    space = {"C": (0.14, 0.29), "E": (0.43, 0.53), "G": (0.01, 0.11)}
    coded = t8.copy()
    for c, (lo, hi) in space.items():
        coded[c] = (t8[c] - (lo + hi) / 2) / ((hi - lo) / 2)
    coded.to_csv(tmp_path / "t8_coded.csv", index=False)
    cfg = tmp_path / "g.toml"
    cfg.write_text("[parameters.jkr_surface_energy]\nhigh = 0.11\n")
    runs = [
        ["run-pb", "--responses", str(PAPER / "table6_pb.csv"), "--coded", "--alpha", "0.1",
         "--out", "pb", "--name", "x", "--config", str(cfg), "--set", "campaign.seed=1"],
        ["steepest", "--responses", "t8_coded.csv", "--coded", "--from", "pb", "--out", "st",
         "--factors", "C,E,G", "--mode", "paper", "--name", "x", "--config", str(cfg), "--replicates", "1"],
        ["ccd", "--responses", str(PAPER / "table10_ccd.csv"), "--coded", "--factors", "C,E,G",
         "--target", "42.3", "--region", "factorial", "--out", "ccd", "--name", "x", "--replicates", "1"],
        ["pso-bp", "--responses", str(PAPER / "table10_ccd.csv"), "--coded", "--factors", "C,E,G",
         "--target", "42.3", "--seed", "1", "--hidden", "7", "--trainer", "lm", "--out", "p",
         "--name", "x", "--config", str(cfg), "--set", "campaign.seed=1"],
        ["predict", "p/model.pt", "C=0.17", "E=0.45", "G=0.03"],
        ["run-pb", "--backend", standin, "--fidelity", "quick", "--jobs", "2", "--executor", "local",
         "--retry-failed", "--quiet", "--name", "sim", "--config", str(cfg), "--replicates", "2",
         "--center-points", "1"],
        ["verify", "--from", "ccd", "--seeds", "2", "--backend", standin, "--name", "sim", "--jobs", "1",
         "--out", "v", "--quiet", "--executor", "local", "--fidelity", "quick", "--retry-failed"],
        ["calibrate", "--method", "bo", "--factors", "C,E,G", "--budget", "12", "--tolerance-percent", "50",
         "--target", "42.3", "--max-verify", "3", "--backend", standin, "--name", "sim", "--out", "bo",
         "--quiet", "--jobs", "2", "--fidelity", "quick", "--executor", "local", "--retry-failed",
         "--config", str(cfg), "--set", "campaign.seed=3"],
        ["report", "--name", "sim", "--config", str(cfg)],
        ["status", "--name", "sim", "--config", str(cfg), "--set", "campaign.seed=2", "--json"],
        ["status", "--out", "runs/sim", "--watch", "1"],
        ["config", "--config", str(cfg), "--set", "campaign.seed=2"],
    ]
    for argv in runs:
        r = CliRunner().invoke(main, argv)
        assert r.exit_code in (0, 3), (argv, r.output)
        assert "internal: options" not in r.output, (argv, r.output)
    assert "pb        done" in CliRunner().invoke(main, ["status", "--name", "sim"]).output
    st = json.loads((tmp_path / "st" / "summary.json").read_text())
    # --coded was honoured: the coded path gives Table 8's natural levels back
    steps = pd.DataFrame(st["steps"])
    assert np.allclose(steps[["C", "E", "G"]].to_numpy(), t8[["C", "E", "G"]].to_numpy(), atol=1e-9)
    assert json.loads((tmp_path / "ccd" / "summary.json").read_text())["design"]["search_shape"] == "cube"
    shutil.rmtree(tmp_path / "runs", ignore_errors=True)


def test_every_accepted_option_is_read_by_the_other_commands(files, tmp_path, monkeypatch):
    """simulate (on the fake LIGGGHTS), measure, campaign, lab and materials, each with every
    option, under STRAWCAL_CHECK_OPTIONS."""
    import sys
    root = Path(__file__).resolve().parents[1]
    wrapper = tmp_path / "bin" / "liggghts"
    wrapper.parent.mkdir()
    wrapper.write_text(f'#!/bin/sh\nexec {sys.executable} {root / "tests" / "fake_liggghts.py"} "$@"\n')
    wrapper.chmod(0o755)
    monkeypatch.setenv("STRAWCAL_LIGGGHTS", str(wrapper))
    monkeypatch.setenv("FAKE_LIGGGHTS_STATE", str(tmp_path / "calls.txt"))
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("STRAWCAL_CHECK_OPTIONS", "1")
    standin = "python:strawcal.standin:paper_response"
    (tmp_path / "bd.csv").write_text("density_kg_m3\n40\n41\n42\n")
    (tmp_path / "my.toml").write_text("[campaign]\nname = \"mine\"\n")
    runs = [
        ["simulate", "--fidelity", "tiny", "--seed", "3", "--out", "sim", "--no-views", "--json",
         "--set", 'material.straw.density_mode="particle"', "--set", "G=0.05", "--config", "my.toml"],
        ["measure", str(files / "pile.png"), "--roi", "0,0,200,120", "--mm-per-px", "0.5", "--threshold",
         "otsu", "--polarity", "dark", "--band", "0.2,0.8", "--base-row", "109", "--overlay", "ov.png",
         "--json"],
        ["measure", str(files / "pile.png"), "--reference-mm", "100"],
        ["campaign", "--method", "classic", "--backend", standin, "--out", "camp",
         "--jobs", "2", "--fidelity", "quick", "--executor", "local", "--retry-failed", "--quiet",
         "--config", "my.toml", "--set", "campaign.seed=5", "--replicates", "1"],
        ["lab", "bd.csv", "--kind", "bulk_density", "--into", "my.toml", "--json"],
        ["materials", "add", "--from-campaign", "camp", "--name", "mine", "--db", "m.sqlite",
         "--config", "my.toml", "--set", "campaign.seed=5"],
        ["materials", "list", "--db", "m.sqlite"],
        ["materials", "show", "mine", "--db", "m.sqlite"],
        ["materials", "export", "mine", "--format", "csv", "--set", "SET_ID", "--out", "mine.csv", "--db", "m.sqlite"],
    ]
    set_id = ""
    for argv in runs:
        r = CliRunner().invoke(main, [set_id if a == "SET_ID" else a for a in argv])
        assert r.exit_code == 0, (argv, r.output)
        assert "internal: options" not in r.output, (argv, r.output)
        if argv[:2] == ["materials", "add"]:
            set_id = r.output.split("added parameter set ")[1].split()[0]
    assert json.loads((tmp_path / "sim" / "result.json").read_text())["parameters"]["jkr_surface_energy"] == 0.05
    assert not (tmp_path / "sim" / "views").exists()  # --no-views was honoured
    assert (tmp_path / "ov.png").is_file() and (tmp_path / "mine.csv").read_text().startswith("parameter,value")
    assert "bulk_density_kg_m3 = 41" in (tmp_path / "my.toml").read_text()
