"""Integration tests on the real `liggghts` binary at tiny fidelity (never skipped in CI)."""

import json
from pathlib import Path

import pytest
from click.testing import CliRunner
from strawcal_cli.main import main

from strawcal.deck import RunSpec, copy_deck, deck_context, render_deck, write_deck
from strawcal.runner import run_liggghts

pytestmark = pytest.mark.liggghts


def _tiny_seed7(out: Path, *sets: str):
    """`strawcal simulate` at tiny, seed 7, no views, with the particle density as given (no
    density match) and ``sets`` on top: the CLI's result and the run's result.json."""
    args = ["simulate", "--fidelity", "tiny", "--seed", "7", "--no-views", "--out", str(out),
            "--set", 'material.straw.density_mode="particle"']
    r = CliRunner().invoke(main, [*args, *(x for s in sets for x in ("--set", s))])
    return r, json.loads((out / "result.json").read_text())


def test_tiny_simulation_gives_an_angle(liggghts, tmp_path):
    out = tmp_path / "tiny"
    r = CliRunner().invoke(main, ["simulate", "--fidelity", "tiny", "--seed", "7",
                                  "--set", "G=0.015", "--out", str(out)])
    assert r.exit_code == 0, r.output
    res = json.loads((out / "result.json").read_text())
    assert res["status"] == "ok", res["reason"]
    assert 5 < res["angle_deg"] < 85
    # the progress it printed from the log LIGGGHTS was writing: every phase, in order
    said = [x.split("] ")[1].split()[0] for x in r.output.splitlines() if x.startswith("  [") and "next:" in x]
    assert said == ["settled", "filled", "lifted", "rest", "done"], r.output
    for key in ("reason", "parameters", "seed", "fidelity", "n_particles", "simulated_time_s",
                "wall_time_s", "angle_sd_deg"):
        assert key in res
    assert res["n_particles"] > 200 and res["simulated_time_s"] > 0.3
    assert res["simulated_time_s"] == pytest.approx(int(res["phases"]["done"]["step"]) * res["timestep_s"])
    assert res["parameters"]["jkr_surface_energy"] == 0.015
    assert res["profile"]["n_valid_sectors"] >= 1
    assert res["image"]["n_flanks"] >= 4
    # the image and the geometric angle are both reported; they must be in the same range
    assert abs(res["image"]["angle_deg"] - res["profile"]["angle_deg"]) < 25
    assert len(list((out / "views").glob("view_*.png"))) == 4
    for f in ("in.repose", "log.liggghts", "final.dump", "filled.dump", "tube.stl", "README.md"):
        assert (out / f).is_file()
    # the fill is weighed as LIGGGHTS weighs it: density x union volume = its inserted mass
    import re

    from strawcal.bulk import union_volume_inside
    from strawcal.dump import read_dump
    inserted = float(re.search(r"inserted \d+ particle templates \(mass ([0-9.e+-]+)\)",
                               (out / "log.liggghts").read_text()).group(1))
    filled = read_dump(out / "filled.dump")
    union = union_volume_inside(filled["x"], filled["y"], filled["z"], filled["radius"], 0.1, 0.2)
    assert union * res["particle_density_kg_m3"] == pytest.approx(inserted, rel=0.01)
    assert res["bulk_density_kg_m3"] == pytest.approx(45.82, rel=0.06)
    # what the config put into it, for stored_runs to compare runs by
    assert res["inputs"]["apparatus"]["lift_speed_m_s"] == 0.6 and res["inputs"]["fidelity"]["name"] == "tiny"
    assert res["inputs"]["particles"]["curvature_deg"] == 0 and res["inputs"]["contact"]["tangential_reduce"]


def test_the_blow_up_watch_reads_the_real_log_while_liggghts_writes_it(liggghts, tmp_path, monkeypatch):
    # with every sphere count taken for a blow-up, the watch must stop the real binary at the
    # first thermo table it flushes, in the fill, and record the run as unstable
    from strawcal import runner
    monkeypatch.setattr(runner, "WATCH_INTERVAL_S", 0.2)
    monkeypatch.setattr(runner, "blew_up", lambda lost, peak: peak > 0)
    out = tmp_path / "run"
    r = CliRunner().invoke(main, ["simulate", "--fidelity", "tiny", "--no-views", "--out", str(out),
                                  "--set", 'material.straw.density_mode="particle"'])
    res = json.loads((out / "result.json").read_text())
    assert r.exit_code == 3 and res["status"] == "unstable", res["reason"]
    assert "strawcal stopped LIGGGHTS at step" in res["reason"] and "filled" not in res["phases"]
    assert res["angle_deg"] is None and not (out / "final.dump").exists()


def test_the_watch_sees_the_lift_while_it_runs(liggghts, tmp_path, monkeypatch):
    # the lift is one long `run`: the deck flushes each thermo line (thermo_modify flush), so
    # the watch reads steps past the fill before the lift has ended, where blow-ups come
    from strawcal import runner
    seen, poll = [], runner._LogWatch.poll

    def recorded(self):
        blown = poll(self)
        seen.append((self.phase, self.ledger.step))
        return blown

    monkeypatch.setattr(runner, "WATCH_INTERVAL_S", 0.05)
    monkeypatch.setattr(runner._LogWatch, "poll", recorded)
    out = tmp_path / "run"
    r, res = _tiny_seed7(out)
    assert r.exit_code == 0 and res["status"] == "ok", res["reason"]
    filled, lifted = (int(res["phases"][k]["step"]) for k in ("filled", "lifted"))
    assert any(step is not None and filled < step < lifted for _, step in seen), (filled, lifted, seen)


def _first_run_blows_up(monkeypatch) -> list:
    """Take the first real run for a blow-up (as above), so that the watch stops it in its
    fill; the later ones run as they are. Gives the list of the runs' folders."""
    from strawcal import runner, simulate
    real_run, real_blew_up, runs = simulate.run_liggghts, runner.blew_up, []

    def run_counted(*args, **kwargs):
        runs.append(args[0])
        monkeypatch.setattr(runner, "blew_up", (lambda lost, peak: peak > 0) if len(runs) == 1 else real_blew_up)
        return real_run(*args, **kwargs)

    monkeypatch.setattr(runner, "WATCH_INTERVAL_S", 0.2)
    monkeypatch.setattr(simulate, "run_liggghts", run_counted)
    return runs


def test_a_blown_up_real_run_is_rescued_at_the_smaller_timestep(liggghts, tmp_path, monkeypatch):
    # the rescue runs the same deck again at the smaller timestep to a heap, the first attempt
    # kept beside it
    runs = _first_run_blows_up(monkeypatch)
    out = tmp_path / "run"
    r, res = _tiny_seed7(out, "fidelity.tiny.rescue_timestep_rayleigh_fraction=0.15")
    assert r.exit_code == 0 and res["status"] == "ok", res["reason"]
    assert len(runs) == 2 and 5 < res["angle_deg"] < 85 and "once more at 0.15" in r.output
    blown = res["rescue"]["blown_up"]
    assert "strawcal stopped LIGGGHTS at step" in blown["reason"] and blown["timestep_rayleigh_fraction"] == 0.2
    assert res["timestep_s"] == pytest.approx(blown["timestep_s"] * 0.75, rel=1e-6)
    # each attempt ran a deck of its own, at its own step
    first, second = (next(float(line.split()[1]) for line in (d / "in.repose").read_text().splitlines()
                          if line.startswith("timestep ")) for d in (out / "blown_up", out))
    assert second == pytest.approx(0.75 * first, rel=1e-4) and (out / "final.dump").is_file()
    assert not (out / "blown_up" / "final.dump").exists() and (out / "blown_up" / "attempt.json").is_file()


def test_a_real_fill_that_blows_up_at_its_own_step_is_run_again_at_the_runs(liggghts, tmp_path, monkeypatch):
    # blown up in the fill at 0.35 of the Rayleigh time, the run goes again at tiny's own 0.2
    # throughout (one timestep in its deck) to a heap, with no rescue option set
    runs = _first_run_blows_up(monkeypatch)
    out = tmp_path / "run"
    r, res = _tiny_seed7(out, "fidelity.tiny.fill_timestep_rayleigh_fraction=0.35")
    assert r.exit_code == 0 and res["status"] == "ok", res["reason"]
    assert len(runs) == 2 and 5 < res["angle_deg"] < 85 and "blew up in its fill at 0.35" in r.output
    assert res["fill_timestep_s"] == res["timestep_s"] and res["rescue"]["fill_timestep_rayleigh_fraction"] == 0.0
    assert res["rescue"]["blown_up"]["fill_timestep_s"] == pytest.approx(1.75 * res["timestep_s"], rel=1e-9)
    steps = [[line for line in (d / "in.repose").read_text().splitlines() if line.startswith("timestep ")]
             for d in (out / "blown_up_fill", out)]
    assert [len(s) for s in steps] == [2, 1] and (out / "final.dump").is_file()


def test_the_fill_steps_at_its_own_timestep_and_the_rest_at_the_runs(liggghts, tmp_path):
    # the fill at 0.35 of the Rayleigh time, the rest at tiny's 0.2: the deck switches after
    # the settled fill and carries the step counter on, so that step x timestep stays the time
    out = tmp_path / "run"
    r, res = _tiny_seed7(out, "fidelity.tiny.fill_timestep_rayleigh_fraction=0.35")
    assert r.exit_code == 0 and res["status"] == "ok", res["reason"]
    dt, dt_fill = res["timestep_s"], res["fill_timestep_s"]
    assert dt_fill == pytest.approx(1.75 * dt, rel=1e-9) and 5 < res["angle_deg"] < 85
    steps = [float(line.split()[1]) for line in (out / "in.repose").read_text().splitlines()
             if line.startswith("timestep ")]
    assert steps == pytest.approx([dt_fill, dt], rel=1e-6)
    settled, filled, done = (int(res["phases"][k]["step"]) for k in ("settled", "filled", "done"))
    # after the switch the strike-off settles for one check interval (0.01 s at tiny)
    assert filled - round(settled * dt_fill / dt) == round(0.01 / dt)
    assert res["simulated_time_s"] == pytest.approx(done * dt) and done > filled
    assert res["inputs"]["fidelity"]["fill_timestep_rayleigh_fraction"] == 0.35
    # the progress lines count the fill's steps at its own step
    assert "settled (rms velocity" in r.output and f"at step {settled}, {settled * dt_fill:.3f} s simulated" in r.output


def test_curved_straws_run_on_real_liggghts(liggghts, tmp_path):
    """A bent straw is a template LIGGGHTS accepts: its file holds the arc, and the run ends
    with a measured pile and records the curvature it ran with."""
    import numpy as np

    out = tmp_path / "bent"
    r = CliRunner().invoke(main, ["simulate", "--fidelity", "tiny", "--seed", "7", "--set", "particles.curvature_deg=90",
                                  "--set", 'material.straw.density_mode="particle"',
                                  "--set", "material.straw.density_kg_m3=107.4", "--out", str(out)])
    assert r.exit_code == 0, r.output
    res = json.loads((out / "result.json").read_text())
    assert res["status"] == "ok", res["reason"]
    assert res["inputs"]["particles"]["curvature_deg"] == 90 and 5 < res["angle_deg"] < 85
    upper = np.loadtxt(out / "straw_upper_hollow.multisphere")
    assert np.ptp(upper[:, 2]) > 0.2 * np.ptp(upper[:, 0])  # an arc, not a line
    assert "curvature 90 deg" in (out / "straw_upper_hollow.multisphere").read_text()


def test_same_inputs_give_the_same_deck_byte_for_byte(config):
    spec = RunSpec({"jkr_surface_energy": 0.02}, 3, "tiny")
    a = render_deck(deck_context(config, spec, "x")[0])
    b = render_deck(deck_context(config, spec, "x")[0])
    assert a == b
    assert render_deck(deck_context(config, RunSpec({}, 4, "tiny"), "x")[0]) != a
    assert "soft_particles  yes" in a and "hard_particles  yes" in a and "cohesion sjkr" in a
    assert "orientation random" in a and "shell" not in a


def test_fill_to_the_brim_inserts_above_the_cylinder_and_strikes_off_at_its_top(config):
    from strawcal.config import load_config

    spec = RunSpec({}, 3, "quick")
    base, _ = deck_context(config, spec, "x")
    brim, _ = deck_context(load_config(overrides={"fidelity.quick.fill_height_ratio": 3.0}), spec, "x")
    h, r = base["cylinder_height"], base["radius"]
    assert base["fill_z_high"] == pytest.approx(h - 1.05 * r)
    assert brim["fill_z_high"] == pytest.approx(3.0 * h - 1.05 * r)
    assert brim["z_max"] > brim["fill_z_high"] + r  # the insertion region is inside the box
    assert brim["strike_z"] == base["strike_z"] == pytest.approx(h)
    assert brim["fill_radius"] < brim["cylinder_radius"]  # straws above the tube fall into it


def test_copy_deck_takes_the_deck_and_its_inputs_only(config, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    write_deck(run, config, RunSpec({}, 3, "tiny"), "x")
    (run / "final.dump").write_text("output\n")
    (run / "post" / "particles_final.vtp").write_text("output\n")
    hand = copy_deck(run, tmp_path / "hand")
    copied = sorted(p.name for p in hand.iterdir())
    assert copied == sorted(p.name for p in run.iterdir() if p.name != "final.dump")
    assert not any((hand / "post").iterdir())  # the output folders the deck writes into, empty
    assert "in.repose" in copied and "tube.stl" in copied
    assert any(n.startswith("straw_") and n.endswith(".multisphere") for n in copied)


def test_a_deck_liggghts_rejects_is_a_failed_run(liggghts, tmp_path):
    (tmp_path / "in.bad").write_text("units si\nfix nonsense all no_such_style 1\n")
    out = run_liggghts(tmp_path, "in.bad", timeout_s=60)
    assert out.status == "failed"
    assert "LIGGGHTS error" in out.reason


def test_pack_and_lift_decks_split_the_test_at_the_strike_off(config):
    base = {}
    pack = render_deck(deck_context(config, RunSpec(base, 3, "tiny", "pack"), "x")[0])
    lift = render_deck(deck_context(config, RunSpec(base, 3, "tiny", "lift", "p1"), "x")[0])
    assert "write_restart   packing.restart" in pack and "insert/pack" in pack
    assert "move/mesh" not in pack and "final.dump" not in pack
    assert "read_restart    packing.restart" in lift and "create_box" not in lift
    assert "insert/pack" not in lift and "move/mesh" in lift
    # after a restart the contact properties are new fixes, so stored values never come back
    assert "fix c4 all property/global coefficientFriction" in lift and "fix m4" not in lift
    with pytest.raises(Exception, match="needs the id of its packing"):
        RunSpec(base, 3, "tiny", "lift")


def test_rest_checkpoints_extend_the_deck_after_its_final_pile(config):
    from strawcal.config import load_config
    from strawcal.deck import run_id_for
    plain = render_deck(deck_context(config, RunSpec({}, 3, "tiny"), "x")[0])
    assert "rest_1.dump" not in plain and "upto" not in plain
    plain_cfg = load_config()
    cfg = load_config(overrides={"fidelity.tiny.rest_checkpoints_s": [0.5, 1.5]})
    deck = render_deck(deck_context(cfg, RunSpec({}, 3, "tiny"), "x")[0])
    # the run's own final pile comes first, the checkpoints after it, in order
    order = [deck.index(k) for k in ("variable        lifted equal ${nstep}", "final.dump", "undump          frames",
                                      "rest_1.dump", "rest_2.dump", "phase=done")]
    assert order == sorted(order)
    assert 'if "${nstep} < ${cp2}" then "run ${cp2} upto"' in deck
    spec = RunSpec({}, 3, "tiny")
    assert run_id_for(cfg, spec, "v") != run_id_for(plain_cfg, spec, "v")


def test_bulk_matched_density_is_found_once_and_reused(liggghts, config, tmp_path):
    from strawcal.density import resolve_density

    lines = []
    cfg, match = resolve_density(config, "tiny", tmp_path / "d", log=lines.append)
    assert match.mode == "bulk-matched" and cfg.density_matched_for == "tiny"
    assert abs(match.bulk_density_kg_m3 - 45.82) <= 0.03 * 45.82
    assert cfg.straw.density_kg_m3 == match.particle_density_kg_m3 > 2 * 45.82  # loose straw
    steps = len(match.steps)
    fills = sorted(p.name for p in (tmp_path / "d" / match.key).glob("step*"))
    assert len(fills) == 2 * steps and any("step" in line for line in lines)
    again, m2 = resolve_density(config, "tiny", tmp_path / "d", log=lines.append)
    assert m2 == match and again.straw == cfg.straw
    assert sorted(p.name for p in (tmp_path / "d" / match.key).glob("step*")) == fills  # nothing ran


def test_shared_packings_fill_each_seed_once_and_resume(liggghts, config, tmp_path):
    from strawcal.campaign import Evaluator

    ev = Evaluator(config, tmp_path / "c", fidelity="tiny", jobs=2, shared_packings=True)
    pts = [{"G": 0.02}, {"G": 0.05}, {"G": 0.02}, {"G": 0.05}]
    res = ev.evaluate(pts, [1, 1, 2, 2], "t")
    packs = sorted((tmp_path / "c" / "packings").iterdir())
    assert len(packs) == 2 and all((p / "packing.restart").is_file() for p in packs)
    for r in res:
        assert r["status"] == "ok", r["reason"]
        assert r["packing_id"] in {p.name for p in packs} and r["run_id"] not in {p.name for p in packs}
        assert r["density_mode"] == "bulk-matched" and r["particle_density_kg_m3"] > 90
        assert 30 < r["bulk_density_kg_m3"] < 60 and r["angle_deg"] is not None
        assert (tmp_path / "c" / "runs" / r["run_id"] / "packing.restart").is_file()
    # points of one seed share the packing; the re-settle under other contacts moves little
    assert res[0]["packing_id"] == res[1]["packing_id"] != res[2]["packing_id"]
    filled = json.loads((packs[0] / "result.json").read_text())
    assert filled["status"] == "ok" and filled["bulk_density_kg_m3"] > 30
    # a second evaluator on the same store runs nothing: packings and runs are reused
    ev2 = Evaluator(config, tmp_path / "c", fidelity="tiny", jobs=2, shared_packings=True)
    seen = []
    ev2.progress = lambda prog, data: seen.append(data)
    again = ev2.evaluate(pts, [1, 1, 2, 2], "t")
    assert [r["run_id"] for r in again] == [r["run_id"] for r in res]
    assert all(d is None for d in seen)  # only the summary callbacks, no finished run
    # without shared packings the same points are other runs, each with its own fill
    own = Evaluator(config, tmp_path / "c", fidelity="tiny", jobs=2,
                    shared_packings=False).evaluate(pts[:1], [1], "o")
    assert own[0]["packing_id"] is None and own[0]["run_id"] != res[0]["run_id"]
    # the report states the mode, the particle density and what the fills weighed
    from strawcal.report import write_report
    md = write_report(config, tmp_path / "c").read_text()
    assert "Density mode bulk-matched" in md and "runs with" in md and "filled at" in md
    assert "4 of 5 runs started from 2 shared packings" in md


def test_noise_study_prints_its_figures_at_tiny(liggghts, tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, str(root / "benchmarks" / "noise_study.py"), "--fidelity", "tiny",
                        "--seeds", "2", "--rest", "0.5", "--out", str(tmp_path / "n"),
                        "--records", str(tmp_path / "rec")],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    out = r.stdout
    for needle in ("1. measurement only", "view-choice sd of one set", "extractor error: mean",
                   "2. between-seed scatter", "image:", "profile:", "cone:", "bulk density of the fills",
                   "3. rest time", "0.5 s after the lift", "minus the criterion's, same pile"):
        assert needle in out, needle
    # one run per seed: the run stops at its criterion (its angle), then rests on to the
    # checkpoint and measures the pile again there
    from strawcal.config import load_config
    from strawcal.simulate import simulate
    by_seed = {}
    for f in (tmp_path / "n" / "tiny" / "runs").glob("*/result.json"):
        res = json.loads(f.read_text())
        by_seed[res["seed"]] = res
        (cp,) = res["rest_checkpoints"]
        rested = int(res["phases"]["rest"]["step"])
        dt = res["timestep_s"]
        assert res["simulated_time_s"] == pytest.approx(cp["step"] * dt)
        assert cp["step"] > rested and cp["rest_s"] == pytest.approx(0.5, abs=dt)  # to the nearest step
        assert cp["image_angle_deg"] is not None and cp["profile_angle_deg"] is not None
        assert (f.parent / "rest_1.dump").is_file() and int(res["phases"]["done"]["step"]) == cp["step"]
        # ParaView shows the final pile where the criterion stopped, not at the checkpoint
        import xml.etree.ElementTree as ET
        last = max(float(d.get("timestep")) for d in ET.parse(f.parent / "post" / "repose.pvd").iter("DataSet"))
        assert last == pytest.approx(rested * dt, rel=1e-6)
    # the run's own angle is the one a run without checkpoints gets: LIGGGHTS is deterministic
    plain = simulate(load_config(), {}, seed=1, fidelity="tiny", out_dir=tmp_path / "plain",
                     density_cache=tmp_path / "density")
    assert plain.rest_checkpoints == [] and plain.angle_deg == by_seed[1]["angle_deg"]
    assert plain.phases["rest"] == by_seed[1]["phases"]["rest"]
    # the records let a later study add seeds: part 3 takes the recorded runs of other seeds
    # whose run id the current code gives, and no other
    rec = json.loads((tmp_path / "rec" / "tiny_seed2.json").read_text())
    assert rec["run_id"] == by_seed[2]["run_id"] and rec["rest_checkpoints"] == by_seed[2]["rest_checkpoints"]
    (tmp_path / "rec" / "tiny_seed2.json").write_text(json.dumps({**rec, "run_id": "0" * 16}))
    (tmp_path / "rec" / "tiny_seed9.json").write_text("{not json")
    r = subprocess.run([sys.executable, str(root / "benchmarks" / "noise_study.py"), "--fidelity", "tiny",
                        "--first-seed", "3", "--seeds", "1", "--rest", "0.5", "--out", str(tmp_path / "n"),
                        "--records", str(tmp_path / "rec")], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "the runs of seeds 1 added to part 3" in r.stdout, r.stdout
    assert "not used: " in r.stdout and "tiny_seed2.json" in r.stdout
    assert "tiny_seed9.json (not a run record" in r.stdout
    assert "(n = 2)" in r.stdout.split("3. rest time")[1] and "seed 3:" in r.stdout


def test_angle_trends_varies_a_config_key_on_real_liggghts_and_refuses_bad_levels(liggghts, tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "angle_trends.py"
    base = [sys.executable, str(script), "--fidelity", "tiny", "--seeds", "1", "--jobs", "2",
            "--out", str(tmp_path / "t"), "--set", "material.straw.density_mode=\"particle\"",
            "--set", "material.straw.density_kg_m3=107.4"]
    r = subprocess.run(base + ["--levels", "apparatus.lift_speed_m_s=0.6,0.3"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "lift_speed_m_s = 0.600: image" in r.stdout and "lift_speed_m_s = 0.300: image" in r.stdout
    assert r.stdout.count("(n = 1; ") == 2 and "partly standing" in r.stdout
    assert "(n = 1, no interval)" in r.stdout  # one seed: a mean without an interval
    decks = sorted((tmp_path / "t" / "runs").glob("*/in.repose"))
    lifts = sorted(line.split()[-1] for d in decks for line in d.read_text().splitlines()
                   if "move/mesh" in line)
    assert lifts == ["0.3", "0.6"]  # one run per level, each lifting at its own speed
    assert not (tmp_path / "t" / "density").exists()  # "particle" mode: no density match
    for levels, needle in (("apparatus.no_such_key=1,2", "no_such_key"),
                           ("apparatus.lift_speed_m_s=fast", "must be CODE=V1,V2"),
                           ("Q=0.1", "must be CODE=V1,V2")):
        r = subprocess.run(base + ["--levels", levels], capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, (levels, r.stderr)
    # a key given both as levels and under --set would be silently overridden: refused
    r = subprocess.run(base + ["--set", "rolling_friction_straw_straw=0.2", "--levels", "C=0.3"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "give the key once" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run(base + ["--set", "G=0.1"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "varies C and G itself" in r.stderr and "Traceback" not in r.stderr


def _liggghts_under(folder):
    """PIDs of running `liggghts` processes whose working directory lies under ``folder``."""
    import os
    from pathlib import Path
    pids = []
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            if (p / "comm").read_text().strip() == "liggghts" and \
                    os.readlink(p / "cwd").startswith(str(folder)):
                pids.append(int(p.name))
        except OSError:
            continue
    return pids


def test_sigkilled_campaign_leaves_no_liggghts_running(liggghts, tmp_path):
    """LIGGGHTS runs in its own session (a Ctrl-C of the terminal reaches strawcal only), so
    only PR_SET_PDEATHSIG ties it to the campaign: SIGKILL the campaign, not its group."""
    import os
    import signal
    import subprocess
    import sys
    import time
    argv = [sys.executable, "-m", "strawcal_cli.main", "run-pb", "--fidelity", "tiny", "--jobs", "2",
            "--set", 'material.straw.density_mode="particle"', "--set", "campaign.shared_packings=false",
            "--set", "fidelity.tiny.rest_min_s=20", "--set", "fidelity.tiny.rest_max_s=21",
            "--name", "orphans", "--quiet"]  # runs of minutes: they cannot end by themselves
    p = subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 60
        while len(_liggghts_under(tmp_path)) < 2 and time.time() < deadline:
            time.sleep(0.1)
        # at least two: once, in a fresh-clone CI run, three showed at this point (cause not
        # found; perhaps a run ending early while its worker started the next)
        assert len(_liggghts_under(tmp_path)) >= 2, "the campaign never started two LIGGGHTS runs"
    finally:  # never leave the campaign running: it would slow every later test
        p.send_signal(signal.SIGKILL)
        p.wait()
    deadline = time.time() + 3
    while _liggghts_under(tmp_path) and time.time() < deadline:
        time.sleep(0.1)
    left = _liggghts_under(tmp_path)
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert not left, f"LIGGGHTS processes {left} outlived their SIGKILLed campaign"


def test_replicated_screening_and_a_verdict_on_real_liggghts(liggghts, tmp_path, monkeypatch, paper):
    """Issue 14 at tiny on the real binary: a PB design in 2 blocks of shared seeds (one
    packing per block) with a block term, and a verification judged by the equivalence test."""
    import pandas as pd
    monkeypatch.chdir(tmp_path)
    particle = ["--set", 'material.straw.density_mode="particle"', "--set",
                "parameters.jkr_surface_energy.high=0.11"]
    r = CliRunner().invoke(main, ["run-pb", "--fidelity", "tiny", "--replicates", "2", "--name", "rep",
                                  "--quiet", *particle])
    assert r.exit_code == 0, r.output
    assert "replicates: 2 (fixed; 24 simulations)" in r.output
    t = pd.read_csv(tmp_path / "runs/rep/pb/results.csv")
    assert len(t) == 24 and t.groupby("block")["seed"].nunique().tolist() == [1, 1]
    assert len(list((tmp_path / "runs/rep/packings").glob("*/result.json"))) == 2
    a = pd.read_csv(tmp_path / "runs/rep/pb/anova.csv").set_index("source")
    assert a.loc["Block", "df"] == 1 and a.loc["Pure Error", "df"] >= 1
    r = CliRunner().invoke(main, ["ccd", "--responses", str(paper / "table10_ccd.csv"), "--factors", "C,E,G",
                                  "--out", "ccd", *particle])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(main, ["verify", "--from", "ccd", "--fidelity", "tiny", "--seeds", "3",
                                  "--name", "rep", "--quiet", *particle])
    s = json.loads((tmp_path / "runs/rep/verify/summary.json").read_text())
    assert s["verdict"] in ("verified", "consistent", "rejected") and s["n_ok"] + sum(
        run["status"] != "ok" for run in s["runs"]) == 3
    assert r.exit_code == (0 if s["verdict"] == "verified" else 3), r.output
    assert any(line.startswith(s["verdict"].upper() + ":") for line in r.output.splitlines())


def test_multi_fidelity_calibration_on_real_liggghts(liggghts, tmp_path, monkeypatch):
    """Issue 14 item 5 at tiny -> quick on the real binary: both fidelities run, every run
    fills its own packing (mfbo's seeds are never shared), verification is at quick only."""
    import pandas as pd
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(main, [
        "calibrate", "--method", "mfbo", "--fidelities", "tiny,quick", "--costs", "tiny=1,quick=3",
        "--budget", "26", "--ci-half-width", "40", "--factors", "G", "--name", "mf", "--quiet",
        "--set", 'material.straw.density_mode="particle"', "--set", "parameters.jkr_surface_energy.high=0.16"])
    assert r.exit_code in (0, 3), r.output
    s = json.loads((tmp_path / "runs/mf/mfbo/summary.json").read_text())
    h = pd.read_csv(tmp_path / "runs/mf/mfbo/history.csv")
    assert (h.loc[h["kind"] == "initial", "fidelity"].value_counts().to_dict() == {"tiny": 4, "quick": 3})
    assert s["cost_used"] == h["cost"].sum() <= 26
    assert set(h.loc[h["kind"] == "verify", "fidelity"]) <= {"quick"}
    assert not (tmp_path / "runs/mf/packings").exists()
    for run_dir in map(Path, h["run_dir"]):
        res = json.loads(((run_dir if run_dir.is_absolute() else tmp_path / run_dir) / "result.json").read_text())
        # a column left standing by high cohesion is a result too, with its reason
        assert res["packing_id"] is None and res["status"] in ("ok", "standing"), res.get("reason")
    assert (tmp_path / "runs/mf/mfbo/contact_sheet.png").is_file()
    if s["verification"]:  # the budget's reserve forces one once the target set is in the range
        assert s["verification"]["fidelity"] == "quick" and s["verification"]["n_ok"] >= 2
        assert (r.exit_code == 0) == s["success"]


def test_replicates_auto_sizes_a_screening_from_a_real_pilot(liggghts, tmp_path, monkeypatch):
    """Issue 14 item 2 at tiny on the real binary: `--replicates auto` runs the pilot at the
    design centre, takes the noise from it and states N, the noise, the power and the cost."""
    import pandas as pd
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(main, ["run-pb", "--fidelity", "tiny", "--replicates", "auto", "--name", "auto",
                                  "--quiet", "--set", 'material.straw.density_mode="particle"',
                                  "--set", "parameters.jkr_surface_energy.high=0.11",
                                  "--set", "campaign.pilot_seeds=3", "--set", "campaign.max_replicates=2"])
    assert r.exit_code == 0, r.output
    rep = json.loads((tmp_path / "runs/auto/pb/summary.json").read_text())["replication"]
    assert rep["mode"] == "auto" and rep["pilot_runs"] == 3 and rep["replicates"] in (1, 2)
    assert len(rep["pilot_angles_deg"]) >= 2 and rep["noise_sd_deg"] > 0
    assert rep["simulations"] == 12 * rep["replicates"] + 3
    assert (rep["power"] >= 0.8) or (rep["replicates"] == 2 and "max_replicates" in rep["note"])
    assert len(pd.read_csv(tmp_path / "runs/auto/pb/results.csv")) == 12 * rep["replicates"]
    assert f"replicates: {rep['replicates']} (auto; pilot noise sd {rep['noise_sd_deg']:.2f} deg" in r.output


def test_jobs_throughput_benchmark_reads_the_step_rates_of_real_runs(liggghts):
    import re
    import subprocess
    import sys

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "jobs_throughput.py"
    r = subprocess.run([sys.executable, str(script), "--fidelity", "tiny", "--window", "4", "--repeat", "1"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    alone, side = re.findall(r"^window 1, [12] at a time: (.+) steps/s a run$", r.stdout, re.M)
    rates = [float(alone), *map(float, side.split(" and "))]
    assert len(rates) == 3 and all(x > 100 for x in rates), r.stdout  # the same steps in each run
    assert "throughput of two at a time against one" in r.stdout


def test_flexible_stems_reads_what_the_real_binary_offers(liggghts):
    """benchmarks/flexible_stems.py on the real binary: bonds hold their pitch only with the
    molecule exclusion, angle styles are refused, and the beam figures the README quotes."""
    import subprocess
    import sys

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "flexible_stems.py"
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "with neigh_modify exclude molecule: pitch 2.100 mm" in r.stdout
    without = next(ln for ln in r.stdout.splitlines() if "without neigh_modify" in ln)
    assert float(without.split("pitch")[1].split("mm")[0]) > 3.0, without  # pushed apart
    assert "angle_style harmonic refused: True" in r.stdout
    assert "bends 2.33 um" in r.stdout and "35 times shorter" in r.stdout


def test_rest_time_benchmark_measures_the_angle_on_real_paraview_frames(liggghts, tmp_path):
    # two real tiny heaps with frames kept through lift and rest: the angle of each frame after
    # the lift, against the final angle, per time bin; the last frame lies where the pile rests
    import re
    import subprocess
    import sys

    for seed in (1, 2):
        r = CliRunner().invoke(main, ["simulate", "--fidelity", "tiny", "--seed", str(seed), "--set",
                                      'material.straw.density_mode="particle"', "--set", 'fidelity.tiny.vtk="series"',
                                      "--out", str(tmp_path / "probe" / f"seed{seed}")])
        assert r.exit_code == 0, r.output
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "rest_time.py"
    plot = tmp_path / "rest.png"
    r = subprocess.run([sys.executable, str(script), str(tmp_path / "probe"), "--within", "30", "--plot", str(plot)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "2 heaps with frames every 0.02 s after the lift" in r.stdout, r.stdout
    finals = re.findall(r"final ([\d.]+) deg \(stored ([\d.]+)\)", r.stdout)
    assert len(finals) == 2 and all(a == b for a, b in finals)  # measured as the run measured its pile
    assert re.search(r"^\s+0\.00- 0\.02\s+2\s+[+-]\d", r.stdout, re.M), r.stdout
    assert "every 95 % CI lies within +-30 deg of the final angle" in r.stdout
    assert len(re.findall(r"within \+-30 deg of its final angle from [\d.]+ s on: the last", r.stdout)) == 2
    assert "of the rest after each heap's angle was set (within +-30 deg)" in r.stdout and "(n = 2 heaps)" in r.stdout
    share = re.search(r"the rest took (\d+)-(\d+) % of these runs' LIGGGHTS time \(by their logs' time stamps, n = 2\)",
                      r.stdout)
    assert share and 0 <= int(share.group(1)) <= int(share.group(2)) <= 100, r.stdout
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = subprocess.run([sys.executable, str(script), str(tmp_path), "--within", "0"], capture_output=True, text=True)
    assert r.returncode == 2 and "--within 0: must be a positive number" in r.stderr
