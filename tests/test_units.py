"""Unit tests of the pieces other tests lean on: coded <-> natural scaling, run-id stability,
the standing classification, the silhouette renderer and the HTML report."""

import math
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from strawcal.config import load_config
from strawcal.deck import RunSpec, deck_context, render_deck, run_id_for
from strawcal.dump import Snapshot
from strawcal.geometric import PileShape, is_standing
from strawcal.render import measure_views, silhouette
from strawcal.space import Factor, ParameterSpace

PAPER = Path(__file__).resolve().parents[1] / "src" / "strawcal" / "data" / "paper"


def test_coded_and_natural_scaling_round_trip():
    space = ParameterSpace((Factor("C", "rolling_friction_straw_straw", "", 0.14, 0.29, 0.18),
                            Factor("G", "jkr_surface_energy", "J/m2", 0.01, 0.11, 0.06)))
    nat = space.to_natural(np.array([[-1, -1], [0, 0], [1, 1], [1.68179, -0.5]]))
    assert nat[0].tolist() == [0.14, 0.01] and nat[2].tolist() == [0.29, 0.11]
    assert nat[1] == pytest.approx([0.215, 0.06])
    assert nat[3] == pytest.approx([0.215 + 1.68179 * 0.075, 0.06 - 0.025])
    assert space.to_coded(nat) == pytest.approx(np.array([[-1, -1], [0, 0], [1, 1], [1.68179, -0.5]]))
    # the same level reached by different arithmetic gives the same natural value (run ids)
    narrowed = space.with_range("G", 0.01, 0.06)
    assert narrowed.to_natural(np.array([[0, 1]]))[0, 1] == space.to_natural(np.array([[0, 0]]))[0, 1]
    with pytest.raises(Exception, match="does not fit 2 factors"):
        space.to_natural(np.zeros((1, 3)))


def test_natural_pb_replay_is_coded_by_the_files_own_levels(config, tmp_path):
    from strawcal.stages.pb import run_pb

    coded = run_pb(config, tmp_path / "c", responses=PAPER / "table6_pb.csv", coded=True)
    t6 = pd.read_csv(PAPER / "table6_pb.csv")
    # natural levels on ranges unlike the config's: coded by the file, the effects are the same
    nat = t6.copy()
    for code in "ABCDEFG":
        nat[code] = 10.0 + 0.5 * t6[code] if code != "G" else 0.5 + 0.25 * t6[code]
    nat.to_csv(tmp_path / "nat.csv", index=False)
    s = run_pb(config, tmp_path / "n", responses=tmp_path / "nat.csv")
    assert s.effects == pytest.approx(coded.effects) and s.ranking == coded.ranking
    assert "coded by the file's own low and high levels" in s.coding
    assert s.factors["G"]["low"] == 0.25 and s.factors["G"]["high"] == 0.75


def test_run_ids_depend_on_the_inputs_only(config, monkeypatch):
    """A run's id hashes its resolved inputs; this golden id changes only when those do (the
    template text is pinned here, so edits to the deck template are not what this guards)."""
    import strawcal.deck as deck

    monkeypatch.setattr(deck, "template_text", lambda: "pinned template")
    cfg = load_config(overrides={"material.straw.density_mode": "particle"})
    spec = RunSpec({"jkr_surface_energy": 0.05}, 7, "tiny")
    rid = run_id_for(cfg, spec, "LIGGGHTS-PUBLIC 3.8.0")
    assert rid == run_id_for(cfg, RunSpec({"jkr_surface_energy": 0.050000000000}, 7, "tiny"),
                             "LIGGGHTS-PUBLIC 3.8.0")
    assert rid != run_id_for(cfg, RunSpec({"jkr_surface_energy": 0.05}, 8, "tiny"), "LIGGGHTS-PUBLIC 3.8.0")
    assert rid != run_id_for(cfg, spec, "LIGGGHTS-PUBLIC 3.9.0")
    # options that do not shape a run leave its id alone
    other = load_config(overrides={"material.straw.density_mode": "particle", "campaign.name": "other",
                                   "campaign.bo_budget": 99, "campaign.significance_level": 0.05})
    assert run_id_for(other, spec, "LIGGGHTS-PUBLIC 3.8.0") == rid
    assert rid == "fbd1b4d43ff58dad"  # the stored run store's ids: change only on purpose
    # a new particle option at its neutral value keeps the id; set, it makes a new run
    bent = load_config(overrides={"material.straw.density_mode": "particle", "particles.curvature_deg": 60.0})
    assert run_id_for(bent, spec, "LIGGGHTS-PUBLIC 3.8.0") != rid


def test_a_curved_straw_keeps_its_length_pitch_and_mass_share(config):
    """Bent into an arc, each chain keeps its pitch and arc length; the turn between its end
    spheres' tangents is the configured one; a ribbon's rows stay side by side."""
    from strawcal.particles import straw_templates

    fid = config.fidelity("standard")
    straight = straw_templates(config, fid)
    bent = straw_templates(load_config(overrides={"particles.curvature_deg": 90.0}), fid)
    assert [(t.name, t.n_spheres, t.mass_fraction) for t in bent] == \
        [(t.name, t.n_spheres, t.mass_fraction) for t in straight]
    for t in bent:
        c = np.array(t.centres())
        assert c[:, 1].max() - c[:, 1].min() == pytest.approx((t.rows - 1) * t.spacing_m)
        row = c[: t.n_spheres // t.rows]
        steps = np.diff(row, axis=0)
        if len(row) < 3:
            continue
        bend = (len(row) - 1) * t.spacing_m / (math.pi / 2)  # the arc's radius
        chord = 2 * bend * math.sin(t.spacing_m / (2 * bend))
        assert np.linalg.norm(steps, axis=1) == pytest.approx(chord)  # equal pitch along the arc
        turn = math.degrees(math.atan2(steps[-1, 2], steps[-1, 0]) - math.atan2(steps[0, 2], steps[0, 0]))
        assert turn == pytest.approx(90.0 * (len(row) - 2) / (len(row) - 1))  # tangents of the chords
        assert abs(c[:, 2].mean()) < 1e-12 and np.ptp(c[:, 2]) > 0.2 * np.ptp(c[:, 0])
    assert np.ptp(np.array(straight[0].centres())[:, 2]) == 0
    # straight straw hashes as before the option (run ids, density matches); bent, its own
    from strawcal.density import _key
    assert "curvature_deg" not in config.particles.physics()
    bent_cfg = load_config(overrides={"particles.curvature_deg": 90.0})
    assert _key(bent_cfg, "quick", "v") != _key(config, "quick", "v")
    with pytest.raises(Exception, match="curvature_deg"):
        load_config(overrides={"particles.curvature_deg": 200.0})


def test_no_rescue_hashes_as_before_the_option_and_a_rescue_hashes_its_own(config):
    spec = RunSpec({}, 3, "standard")
    # off, the option is not in what a run's id hashes, so no stored run's id changes
    assert "rescue_timestep_rayleigh_fraction" not in config.fidelity("standard").physics()
    rescued = load_config(overrides={"fidelity.standard.rescue_timestep_rayleigh_fraction": 0.1})
    assert rescued.fidelity("standard").physics()["rescue_timestep_rayleigh_fraction"] == 0.1
    assert run_id_for(rescued, spec, "v") != run_id_for(config, spec, "v")
    # so is the fill's own step: off, not hashed; on, its own id and its own deck
    assert "fill_timestep_rayleigh_fraction" not in config.fidelity("standard").physics()
    split = load_config(overrides={"fidelity.standard.fill_timestep_rayleigh_fraction": 0.25})
    assert run_id_for(split, spec, "v") != run_id_for(config, spec, "v")
    ctx, plain = deck_context(split, spec, "x")[0], deck_context(config, spec, "x")[0]
    assert ctx["timestep"] == plain["timestep"] and ctx["fill_timestep"] == pytest.approx(ctx["timestep"] * 0.25 / 0.15)
    assert "reset_timestep" in render_deck(ctx) and "reset_timestep" not in render_deck(plain)
    # a shared packing's lift run fills nothing: one step throughout
    lift = deck_context(split, RunSpec({}, 3, "standard", "lift", "p1"), "x")[0]
    assert lift["fill_timestep"] == lift["timestep"] and "reset_timestep" not in render_deck(lift)


@pytest.mark.parametrize("final,filled,wall,standing", [
    (PileShape(0.10, 0.030), PileShape(0.11, 0.030), None, True),    # kept height and footprint
    (PileShape(0.10, 0.060), PileShape(0.11, 0.030), 80.0, True),    # spread but near-vertical walls
    (PileShape(0.10, 0.060), PileShape(0.11, 0.030), 45.0, False),   # spread with a repose slope
    (PileShape(0.05, 0.030), PileShape(0.11, 0.030), 85.0, False),   # lost half its height
    (PileShape(0.088, 0.030), PileShape(0.11, 0.030), None, False),  # exactly 80 %: collapsed
])
def test_standing_classification(final, filled, wall, standing):
    assert is_standing(final, filled, 0.0315, wall) is standing


def _cone(angle_deg, base_radius, r, rng):
    h = base_radius * math.tan(math.radians(angle_deg))
    p = rng.uniform([-base_radius, -base_radius, 0], [base_radius, base_radius, h], (60000, 3))
    inside = p[:, 2] + r <= (base_radius - np.hypot(p[:, 0], p[:, 1])) * math.tan(math.radians(angle_deg))
    p = p[inside & (p[:, 2] >= r)][:6000]
    return Snapshot(0, {"x": p[:, 0], "y": p[:, 1], "z": p[:, 2], "radius": np.full(len(p), r)})


def test_silhouette_renders_at_scale_and_measures_a_cone_of_known_slope():
    one = Snapshot(0, {"x": np.array([0.0]), "y": np.array([0.0]), "z": np.array([0.002]),
                       "radius": np.array([0.002])})
    img = silhouette(one, 0.0, mm_per_px=0.25)
    dark = np.argwhere(img < 128)
    assert np.ptp(dark[:, 1]) + 1 == pytest.approx(16, abs=1) and np.ptp(dark[:, 0]) + 1 == pytest.approx(16, abs=1)
    assert img[-19:].min() == 220  # nothing drawn below the plate (row -20 is z = 0)
    rng = np.random.default_rng(3)
    for true in (32.0, 45.0):
        got = measure_views(_cone(true, 0.08, 0.002, rng), None, n_views=4)["angle_deg"]
        assert got == pytest.approx(true, abs=3.0), (true, got)


def _two_slope_pile(rng, steep_deg=50.0, shallow_deg=25.0, top=0.06, r=0.002, n=12000):
    """Spheres filling a pile steep at the top over a shallow toe, the kink at half its height."""
    steep, shallow = math.tan(math.radians(steep_deg)), math.tan(math.radians(shallow_deg))
    r_top = top / steep
    r_toe = (r_top - 0.5 * top / steep) + 0.5 * top / shallow
    p = rng.uniform([-r_toe, -r_toe, r], [r_toe, r_toe, top], (200000, 3))
    rho = np.hypot(p[:, 0], p[:, 1])
    p = p[p[:, 2] + r <= np.maximum(steep * (r_top - rho), shallow * (r_toe - rho))][:n]
    return Snapshot(0, {"x": p[:, 0], "y": p[:, 1], "z": p[:, 2], "radius": np.full(len(p), r)})


def test_the_flank_band_picks_the_part_of_a_two_slope_pile_it_fits():
    """The lower half of a 50-over-25 deg pile reads the toe, the upper half the top, 20-80 %
    lies between."""
    pile = _two_slope_pile(np.random.default_rng(5))
    got = {band: measure_views(pile, None, n_views=4, band=band) for band in ((0.0, 0.5), (0.5, 1.0), (0.2, 0.8))}
    assert got[(0.0, 0.5)]["angle_deg"] == pytest.approx(25.0, abs=3.0)
    assert got[(0.5, 1.0)]["angle_deg"] == pytest.approx(50.0, abs=4.0)
    assert 25.0 + 3.0 < got[(0.2, 0.8)]["angle_deg"] < 50.0 - 3.0
    assert "0-50 % band" in got[(0.0, 0.5)]["method"] and "20-80 % band" in got[(0.2, 0.8)]["method"]


def test_band_sensitivity_refits_stored_heaps_per_band(tmp_path):
    """benchmarks/band_sensitivity.py on two stored two-slope heaps and a standing column:
    the heaps' lower half reads the toe, and the column is left out and counted."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    rng = np.random.default_rng(7)
    for name, status, shallow in (("seed1", "ok", 25.0), ("seed2", "ok", 28.0), ("seed3", "standing", 25.0)):
        (tmp_path / name).mkdir()
        _write_dump(tmp_path / name / "final.dump", _two_slope_pile(rng, shallow_deg=shallow))
        (tmp_path / name / "result.json").write_text(json.dumps(
            {"fidelity": "standard", "status": status, "angle_deg": 35.0 if status == "ok" else None,
             "inputs": {"fidelity": {"n_views": 4}}}))
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "band_sensitivity.py"
    r = subprocess.run([sys.executable, str(script), str(tmp_path), "--bands", "0,0.5", "0.5,1"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "2 heaps (left out: standing 1)" in r.stdout
    lower = next(ln for ln in r.stdout.splitlines() if ln.startswith("0-50 % |"))
    assert 23.0 < float(lower.split("|")[1].split("+-")[0]) < 30.0, lower
    assert float(lower.split("|")[3].split("deg")[0]) < -3.0, lower  # below 20-80 %, paired
    r = subprocess.run([sys.executable, str(script), str(tmp_path / "none")], capture_output=True, text=True)
    assert r.returncode == 2 and "no runs in" in r.stderr and "Traceback" not in r.stderr


def _write_dump(path, pile) -> None:
    """A LIGGGHTS-style final.dump of a Snapshot's spheres."""
    rows = "\n".join(f"{i + 1} {x:.6e} {y:.6e} {z:.6e} {rad:.6e}" for i, (x, y, z, rad) in
                     enumerate(zip(pile["x"], pile["y"], pile["z"], pile["radius"], strict=True)))
    path.write_text(f"ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n{len(pile)}\nITEM: BOX BOUNDS ff ff ff\n"
                    f"-1 1\n-1 1\n0 1\nITEM: ATOMS id x y z radius\n{rows}\n")


def test_probe_record_keeps_runs_after_their_folders_are_gone(tmp_path):
    """benchmarks/probe_record.py: one row per run, heaps judged with the partly and wholly
    standing columns counted, a profile-only run re-rendered from its dump (or left without
    an image angle when it has none), rows of a vanished folder kept, a plot drawn."""
    import json
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    def store(folder, seed, **result):
        (folder / f"seed{seed}").mkdir(parents=True)
        (folder / f"seed{seed}" / "result.json").write_text(json.dumps(
            {"fidelity": "standard", "parameters": {"jkr_surface_energy": 0.12}, "seed": seed,
             "run_id": f"id{seed}", "inputs": {"fidelity": {"n_views": 4}}, **result}))

    a, b = tmp_path / "probe_a", tmp_path / "probe_b"
    store(a, 1, status="ok", angle_deg=36.0, angle_method="image", image={"views": []})
    store(a, 2, status="ok", angle_deg=40.0, angle_method="image", image={"views": []})
    store(a, 3, status="ok", angle_deg=55.0, angle_method="image", image={"n_flanks": 4, "views": [
        {"left_deg": 20.0, "right_deg": 84.0}, {"left_deg": 77.0, "right_deg": 31.0}]})
    store(a, 4, status="standing", angle_deg=None)
    store(b, 1, status="ok", angle_deg=27.0, angle_method="profile")
    _write_dump(b / "seed1" / "final.dump", _two_slope_pile(np.random.default_rng(11)))
    store(b, 2, status="ok", angle_deg=26.0, angle_method="profile")
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "probe_record.py"
    record, plot = tmp_path / "rec.csv", tmp_path / "p.png"
    r = subprocess.run([sys.executable, str(script), str(a), str(b), "--record", str(record), "--plot", str(plot)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "recorded 6 runs of 2 folders" in r.stdout and "probe_a: 4 runs (ok 3, standing 1)" in r.stdout
    assert "jkr_surface_energy=0.12" in r.stdout
    # two heaps, one partly standing and one standing column: rejected, the lump not in the mean
    assert "REJECTED: 38.00 +- 2.83 deg over 2 seeds, 95 % CI 12.59-63.41 deg" in r.stdout, r.stdout
    assert "a 95 % CI half-width of 2 deg at this sd (of 2 heaps) takes about 11 heaps" in r.stdout  # t_10 2.23 * 2.83 / 11**0.5 < 2
    # the sd of 2 heaps is known to a factor of 50 (chi-square 95 % CI), and half the columns gave no heap
    assert "over the sd's 95 % CI 1.26 to 90.26 deg); at this probe's yield of 2 heaps in 4 runs about 22 runs" \
        in r.stdout, r.stdout
    assert "no heap (stood or partly stood): 2 of 4 (7-93 %) of the finished columns; blown up: 0 of 4 (0-60 %)" \
        in r.stdout, r.stdout  # scipy's Clopper-Pearson intervals of 2 and 0 of 4
    rows = {(x["probe"], x["run"]): x for x in __import__("csv").DictReader(record.open())}
    assert len(rows) == 6 and rows[("probe_a", "seed3")]["partly_standing"] == "True"
    rendered = rows[("probe_b", "seed1")]
    assert rendered["angle_source"] == "re-rendered from final.dump (stored as profile 27.00 deg)"
    assert 28.0 < float(rendered["angle_deg"]) < 47.0  # the two-slope pile's 20-80 % band
    assert rows[("probe_b", "seed2")]["angle_deg"] == "" and "profile only" in rows[("probe_b", "seed2")]["angle_source"]
    assert "probe_b: 2 runs (ok 2)" in r.stdout and "(n = 1: no interval)" in r.stdout
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the folder of probe_b is gone; collecting probe_a again keeps b's rows and replaces a's
    shutil.rmtree(b)
    r = subprocess.run([sys.executable, str(script), str(a), "--record", str(record)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "recorded 4 runs of 1 folders in" in r.stdout and "(6 rows in all)" in r.stdout
    assert "probe_b: 2 runs (ok 2)" in r.stdout
    r = subprocess.run([sys.executable, str(script), "--record", str(record), "--compare", "probe_a", "probe_b"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "probe_a against probe_b: fewer than two heaps on a side" in r.stdout, r.stdout
    # probe_a's lump and standing column against probe_b's one heap (its profile-only run is no finished column)
    p = __import__("scipy").stats.fisher_exact([[2, 2], [0, 1]]).pvalue
    assert ("probe_a against probe_b, no heap (stood or partly stood): 2 of 4 finished columns against 0 of 1 "
            f"(Fisher's exact p = {p:.2f})") in r.stdout, r.stdout
    r = subprocess.run([sys.executable, str(script), "--record", str(record), "--compare", "probe_a", "probe_a"],
                       capture_output=True, text=True, timeout=300)
    half = __import__("scipy").stats.t.ppf(0.975, 2) * 8 ** 0.5  # Welch df 2, se sqrt(8/2 + 8/2)
    assert f"+0.00 deg (n = 2 and 2, Welch 95 % CI {-half:+.2f} to {half:+.2f} deg)" in r.stdout, r.stdout
    # pooled sd 2.83, so the difference's sd is 4: t_17 2.11 * 4 / 18**0.5 < 2 < t_16 2.12 * 4 / 17**0.5
    assert "half-width of 2 deg on this difference takes about 18 heaps a probe at their pooled sd of 2.83 deg" \
        in r.stdout, r.stdout
    assert "over the 4 seeds run in both, 0 blew up in probe_a only and 0 in probe_a only\n" in r.stdout
    r = subprocess.run([sys.executable, str(script), "--record", str(record), "--compare", "probe_a", "nope"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "--compare: no probe 'nope' in the record" in r.stderr
    for bad in ("0", "-1", "nan"):
        r = subprocess.run([sys.executable, str(script), "--record", str(record), "--half-width", bad],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 2 and "above 0" in r.stderr and "Traceback" not in r.stderr, r.stderr
    record.write_text("probe,angle\nx,1\n")
    r = subprocess.run([sys.executable, str(script), "--record", str(record)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 2 and "its columns are not a probe record's" in r.stderr and "Traceback" not in r.stderr


def test_probe_record_says_which_heap_a_rescue_gave(tmp_path):
    import csv
    import json
    import subprocess
    import sys

    run = tmp_path / "probe_c" / "seed4"
    run.mkdir(parents=True)
    blown = "20130 of 21084 spheres left the domain (95 %); lower timestep_rayleigh_fraction"
    run.joinpath("result.json").write_text(json.dumps(
        {"fidelity": "standard", "parameters": {}, "seed": 4, "run_id": "id4", "status": "ok", "reason": "",
         "angle_deg": 46.9, "angle_method": "image", "image": {"views": []}, "wall_time_s": 2315.0,
         "inputs": {"fidelity": {"n_views": 4, "rescue_timestep_rayleigh_fraction": 0.1}},
         "rescue": {"timestep_rayleigh_fraction": 0.1,
                    "blown_up": {"reason": f"{blown} (log: {run}/blown_up/log.liggghts; last lines: x)"}}}))
    # and one whose fill blew up at its own step, rerun at the run's step throughout
    fill = tmp_path / "probe_c" / "seed5"
    fill.mkdir()
    fill.joinpath("result.json").write_text(json.dumps(
        {"fidelity": "standard", "parameters": {}, "seed": 5, "run_id": "id5", "status": "ok", "reason": "",
         "angle_deg": 40.1, "angle_method": "image", "image": {"views": []}, "wall_time_s": 1300.0,
         "inputs": {"fidelity": {"n_views": 4, "timestep_rayleigh_fraction": 0.1,
                                 "fill_timestep_rayleigh_fraction": 0.25}},
         "rescue": {"timestep_rayleigh_fraction": 0.1, "fill_timestep_rayleigh_fraction": 0.0,
                    "blown_up": {"reason": f"{blown} (log: {fill}/blown_up_fill/log.liggghts; last lines: x)"}}}))
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "probe_record.py"
    record = tmp_path / "rec.csv"
    r = subprocess.run([sys.executable, str(script), str(run.parent), "--record", str(record)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    rescued, refilled = csv.DictReader(record.open())
    assert rescued["status"] == "ok" and float(rescued["angle_deg"]) == 46.9
    assert rescued["reason"] == f"rescued at 0.1 of the Rayleigh time after: {blown}"
    assert refilled["reason"] == f"rescued at 0.1 of the Rayleigh time, its fill at 0.25 having blown up, after: {blown}"


def _write_record(path, rows):
    """A probe record (benchmarks/records/standard_probes.csv's columns) of ``rows``, the
    columns they leave out empty."""
    import csv

    columns = ("probe", "run", "seed", "fidelity", "status", "angle_deg", "angle_source", "partly_standing",
               "steep_flanks", "n_flanks", "bulk_density_kg_m3", "particle_density_kg_m3", "wall_time_s",
               "parameters", "inputs", "reason", "run_id", "liggghts_version")
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, columns, restval="")
        w.writeheader()
        w.writerows(rows)
    return path


def test_fill_share_counts_the_fill_and_the_step_ratio(tmp_path):
    """``benchmarks/fill_share.py``: the fill's share of the steps and loop time from the Loop
    lines before the settled fill, and for a run with a fill step of its own the steps taken
    over those its simulated time takes at its main step; a run still going is left out."""
    import json
    import subprocess
    import sys

    def run(name, fill, rest, result):
        d = tmp_path / name
        d.mkdir()
        (d / "log.liggghts").write_text(
            f"Loop time of {fill[0]} on 1 procs for {fill[1]} steps with 100 atoms\n"
            "STRAWCAL phase=settled top=0.1\n"
            f"Loop time of {rest[0]} on 1 procs for {rest[1]} steps with 100 atoms\n")
        if result is not None:
            (d / "result.json").write_text(json.dumps(result))

    # 1,000 fill steps at 2e-5 s and 3,000 at 1e-5 s: 0.05 s, which takes 5,000 at 1e-5 s
    run("a", (30.0, 1000), (70.0, 3000), {"fill_timestep_s": 2e-5, "timestep_s": 1e-5, "simulated_time_s": 0.05})
    run("b", (20.0, 1000), (80.0, 4000), {"fill_timestep_s": 2e-5, "timestep_s": 1e-5, "simulated_time_s": 0.06})
    run("c", (50.0, 2000), (50.0, 2000), {"fill_timestep_s": None, "timestep_s": 1e-5, "simulated_time_s": 0.04})
    # a fill that blew up at its own step and ran again at the main step throughout: no own step
    run("d", (50.0, 2000), (50.0, 2000), {"fill_timestep_s": 1e-5, "timestep_s": 1e-5, "simulated_time_s": 0.04})
    run("still", (50.0, 2000), (50.0, 2000), None)
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "fill_share.py"
    r = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "a: fill 1000 of 4000 steps (25.0 %), 30 of 100 s of loop time (30.0 %); 0.800 times" in r.stdout, r.stdout
    assert "c: fill 2000 of 4000 steps (50.0 %), 50 of 100 s of loop time (50.0 %)\n" in r.stdout, r.stdout
    assert "d: fill 2000 of 4000 steps (50.0 %), 50 of 100 s of loop time (50.0 %)\n" in r.stdout, r.stdout
    assert "still:" not in r.stdout and "over 4 runs: the fill takes 35.3 % of the steps and 37.5 %" in r.stdout
    half = __import__("scipy").stats.t.ppf(0.975, 1) * np.std([0.8, 5 / 6], ddof=1) / 2 ** 0.5
    assert (f"over 2 runs with a fill step of their own: 0.817 times the steps (range 0.800-0.833, 95 % CI of "
            f"the mean {0.8 + 1 / 60 - half:.3f}-{0.8 + 1 / 60 + half:.3f})") in r.stdout, r.stdout


def test_probe_record_trend_finds_the_value_that_meets_the_target_on_a_known_line(tmp_path):
    """``probe_record.py --trend G``: heaps on 30 + 100 G +- 1 deg at three levels (the default
    0.06 one given by no parameter at all) put the target 42.3 deg at G = 0.123; a partly
    standing lump is counted, not fitted; probes that differ in more than G are refused."""
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "probe_record.py"
    rows = []
    for probe, g, params in (("p006", 0.06, ""), ("p012", 0.12, "jkr_surface_energy=0.12"),
                             ("p018", 0.18, "jkr_surface_energy=0.18"), ("other", 0.12, "jkr_surface_energy=0.12 "
                                                                         "static_friction_straw_straw=1")):
        for seed, dy in ((1, -1.0), (2, 1.0)):
            rows.append({"probe": probe, "run": f"seed{seed}", "seed": seed, "fidelity": "standard",
                         "status": "ok", "angle_deg": 30 + 100 * g + dy, "partly_standing": False,
                         "parameters": params, "wall_time_s": 1000})
    rows.append({"probe": "p018", "run": "seed3", "seed": 3, "fidelity": "standard", "status": "ok",
                 "angle_deg": 61.0, "partly_standing": True, "parameters": "jkr_surface_energy=0.18"})
    rows.append({"probe": "p012b", "run": "seed3", "seed": 3, "fidelity": "standard", "status": "ok",
                 "angle_deg": 43.0, "partly_standing": False, "parameters": "jkr_surface_energy=0.12"})
    record = _write_record(tmp_path / "rec.csv", rows)
    plot = tmp_path / "trend.png"
    r = subprocess.run([sys.executable, str(script), "--record", str(record), "--trend", "G", "p006", "p012", "p018",
                        "--trend-plot", str(plot)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "trend of the heaps in jkr_surface_energy (G), n = 6 heaps:" in r.stdout
    assert "0.06: 36.00 +- 1.41 deg over 2 heaps (p006)" in r.stdout
    assert "0.18: 48.00 +- 1.41 deg over 2 heaps (p018; 1 partly standing left out)" in r.stdout
    assert "line: 30.00 +100.00 x deg" in r.stdout and "R2 0.96" in r.stdout, r.stdout
    assert "the line meets it at 0.123;" in r.stdout
    assert "the line and its 95 % band at the probes' levels: 0.06: 36.00 deg (" in r.stdout
    assert "; 0.12: 42.00 deg (" in r.stdout and "; 0.18: 48.00 deg (" in r.stdout
    assert ("pooled over the 3 probes' 7 runs: no heap (stood or partly stood): 1 of 7 (0-58 %) of the finished "
            "columns; blown up: 0 of 7 (0-41 %) of the runs") in r.stdout, r.stdout
    band = r.stdout.split("holds it for G in ")[1].split()
    assert 0.06 < float(band[0]) < 0.123 < float(band[2]) < 0.18, band  # closed on both sides
    r = subprocess.run([sys.executable, str(script), "--record", str(record), "--trend", "G", "p006", "p012+p012b",
                        "p018"], capture_output=True, text=True, timeout=300)  # a level's seeds from two folders
    assert r.returncode == 0 and "0.12: 42.33 +- 1.15 deg over 3 heaps (p012+p012b)" in r.stdout, r.stdout + r.stderr
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = subprocess.run([sys.executable, str(script), "--record", str(record), "--trend", "G", "p006", "other"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "differ in more than jkr_surface_energy: static_friction_straw_straw 1.0 " \
        "against default" in r.stderr and "Traceback" not in r.stderr, r.stderr
    r = subprocess.run([sys.executable, str(script), "--record", str(record), "--trend", "G", "p006", "p012",
                        "--trend-plot", str(tmp_path / "trend.txt")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "must end in .png" in r.stderr and not (tmp_path / "trend.txt").exists()
    r = subprocess.run([sys.executable, str(script), "--record", str(record), "--compare", "p006", "gone",
                        "--plot", str(tmp_path / "new" / "forest.png")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "no probe 'gone' in the record" in r.stderr, r.stderr
    assert not (tmp_path / "new").exists()  # the bad input leaves no folder behind
    r = subprocess.run([sys.executable, str(script), "--record", str(record), "--plot", str(record / "forest.png")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "rec.csv is a file, not a folder" in r.stderr, r.stderr


def test_probe_record_pairs_seeds_and_fills_blow_ups_from_reruns(tmp_path):
    """``--compare`` prints the sd ratio's F interval and pairs the seeds that are heaps in both
    probes (paired t CI); ``--rescue-from`` judges a probe with its blow-ups replaced by the same
    seeds' reruns at both attempts' cost, says which blow-ups had none, and refuses reruns of
    other parameters; ``A+B`` pools two probes of one setting and refuses a repeated seed, other
    parameters and an unknown probe."""
    import subprocess
    import sys

    def run(probe, seed, status, angle=None, params="jkr_surface_energy=0.12", wall=1000, reason=""):
        return {"probe": probe, "run": f"seed{seed}", "seed": seed, "fidelity": "standard", "status": status,
                "angle_deg": angle if angle is not None else "", "partly_standing": False, "parameters": params,
                "wall_time_s": wall, "reason": reason}

    rows = [run("base", 1, "ok", 40.0), run("base", 2, "ok", 42.0), run("base", 3, "unstable", wall=300),
            run("base", 4, "unstable", wall=300), run("small", 1, "ok", 41.0), run("small", 2, "ok", 45.0),
            run("small", 3, "ok", 50.0, wall=2000), run("small", 4, "unstable"),
            run("other", 3, "ok", 50.0, params="jkr_surface_energy=0.2"),
            run("rescued", 4, "ok", 44.0, wall=1500, reason="rescued at 0.1 of the Rayleigh time after: x"),
            run("more", 5, "ok", 43.0), run("more", 6, "ok", 39.0),
            run("again", 1, "ok", 40.5), run("again", 2, "ok", 44.0, wall=500), run("again", 3, "ok", 49.0)]
    record = _write_record(tmp_path / "rec.csv", rows)
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "probe_record.py"

    def probe_record(*args):
        return subprocess.run([sys.executable, str(script), "--record", str(record), *args],
                              capture_output=True, text=True, timeout=300)

    r = probe_record("--compare", "small", "base", "--rescue-from", "base", "small")
    assert r.returncode == 0, r.stderr
    half = __import__("scipy").stats.t.ppf(0.975, 1) * 2 ** 0.5 / 2 ** 0.5  # diffs 1 and 3: sd 2**0.5, n 2
    sd, sd_ref = np.std([41, 45, 50], ddof=1), 2 ** 0.5  # small's heaps against base's 40, 42
    f = __import__("scipy").stats.f
    assert (f"sd ratio {sd / sd_ref:.2f} (95 % CI {sd / sd_ref / f.ppf(0.975, 2, 1) ** 0.5:.2f}-"
            f"{sd / sd_ref / f.ppf(0.025, 2, 1) ** 0.5:.2f}, F, normal heaps") in r.stdout, r.stdout
    assert (f"small against base seed by seed: +2.00 +- 1.41 deg over the 2 seeds a heap in both (1, 2), paired "
            f"95 % CI {2 - half:+.2f} to {2 + half:+.2f} deg") in r.stdout, r.stdout
    p = __import__("scipy").stats.fisher_exact([[1, 3], [2, 2]]).pvalue
    assert f"small against base, blown up: 1 of 4 runs against 2 of 4 (Fisher's exact p = {p:.2f}); over the 4 " \
        "seeds run in both, 0 blew up in small only and 1 in base only (McNemar's exact p = 1.00)" in r.stdout
    assert ("small against base, wall over the 2 seeds that ran without a blow-up in both: median 1000 s "
            "against 1000 s a run") in r.stdout, r.stdout
    assert "base with its blow-ups rerun: 4 runs (ok 3, unstable 1)" in r.stdout, r.stdout
    assert "reruns in place of blow-ups: 1; seeds 3 from small; blow-ups without a rerun: 1 (seeds 4)" in r.stdout
    assert "heaps 40.00, 42.00, 50.00\n" in r.stdout and "wall per run 300-2300 s" in r.stdout, r.stdout
    assert "wall per run 300-1000 s; 0.7 h in all (0.4 h two at a time), 1300 s a heap" in r.stdout, r.stdout
    assert "wall per run 300-2300 s; 1.3 h in all (0.6 h two at a time), 1533 s a heap" in r.stdout, r.stdout
    r = probe_record("--rescue-from", "base", "small", "rescued")  # a rescue's wall already has both attempts
    assert "seeds 3 from small; seeds 4 from rescued\n" in r.stdout and "wall per run 1000-2300 s" in r.stdout, r.stdout
    assert "blown up: 1 of 4 (1-81 %) of the runs, 1 of them rescued by a rerun at a smaller step" in r.stdout, r.stdout
    r = probe_record("--compare", "base", "other")
    assert r.returncode == 0 and "0 seeds a heap in both, no paired interval" in r.stdout, r.stdout
    assert "base against other, wall: no seed ran without a blow-up in both" in r.stdout, r.stdout
    r = probe_record("--rescue-from", "base", "other")
    assert r.returncode == 2 and "other has other parameters than base (jkr_surface_energy=0.2 against " \
        "jkr_surface_energy=0.12)" in r.stderr and "Traceback" not in r.stderr, r.stderr
    r = probe_record("--rescue-from", "base")
    assert r.returncode == 2 and "give the probe and at least one probe of its reruns" in r.stderr, r.stderr
    r = probe_record("--compare", "small+more", "base", "--plot", str(tmp_path / "with_union.png"))
    assert r.returncode == 0, r.stderr  # A+B: one setting's seeds from two folders, and no row of its own
    assert probe_record("--plot", str(tmp_path / "record.png")).returncode == 0
    shape = [__import__("cv2").imread(str(tmp_path / f)).shape for f in ("with_union.png", "record.png")]
    assert shape[0] == shape[1], shape
    assert "small+more: 6 runs (ok 5, unstable 1)\n" in r.stdout and "heaps 41.00, 45.00, 50.00, 43.00, 39.00\n" \
        in r.stdout, r.stdout
    ci = __import__("scipy").stats.ttest_ind([41, 45, 50, 43, 39], [40, 42], equal_var=False).confidence_interval()
    assert (f"small+more against base: +2.60 deg (n = 5 and 2, Welch 95 % CI {ci.low:+.2f} to {ci.high:+.2f} deg)"
            in r.stdout and "+2.00 +- 1.41 deg over the 2 seeds a heap in both (1, 2)" in r.stdout), r.stdout
    r = probe_record("--compare", "small", "again")  # three seeds a heap in both: their angles' Pearson r
    pearson = __import__("scipy").stats.pearsonr([41, 45, 50], [40.5, 44, 49])
    assert ("over the 3 seeds a heap in both (1, 2, 3), paired" in r.stdout and f"Pearson r = "
            f"{pearson.statistic:+.2f} (p = {pearson.pvalue:.2f})" in r.stdout), r.stdout
    # walls 1000, 1000, 2000 s against 1000, 500, 1000 s: the seeds' ratios 1, 2, 2
    assert ("wall over the 3 seeds that ran without a blow-up in both: median 1000 s against 1000 s a run, the "
            "seeds' ratio 2.00 at the median (1.00-2.00)") in r.stdout, r.stdout
    for pool, why in (("small+rescued", "small+rescued: seed 4 is in more than one of small, rescued"),
                      ("base+other", "base+other: other has other parameters than base"),
                      ("base+nope", "no probe 'nope' in the record")):
        r = probe_record("--compare", pool, "base")
        assert r.returncode == 2 and why in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_probe_record_judges_lumps_at_another_count_of_steep_flanks(tmp_path):
    """``--lump-flanks K``: a heap with K steep flanks becomes a lump and a lump with fewer than
    K a heap, in the summary only (the record keeps strawcal's rule); K = 0 is refused."""
    import subprocess
    import sys

    rows = [{"probe": "p", "run": f"seed{s}", "seed": s, "fidelity": "standard", "status": "ok", "angle_deg": a,
             "partly_standing": k >= 2, "steep_flanks": k} for s, a, k in ((1, 40.0, 0), (2, 42.0, 0), (3, 44.0, 0),
                                                                          (4, 50.0, 1), (5, 55.0, 2))]
    record = _write_record(tmp_path / "rec.csv", rows)
    before = record.read_bytes()
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "probe_record.py"

    def probe_record(*args):
        return subprocess.run([sys.executable, str(script), "--record", str(record), *args],
                              capture_output=True, text=True, timeout=300)

    for args, heaps, lumps in (((), "40.00, 42.00, 44.00, 50.00", "55.00 deg"),
                               (("--lump-flanks", "1"), "40.00, 42.00, 44.00", "50.00, 55.00 deg"),
                               (("--lump-flanks", "3"), "40.00, 42.00, 44.00, 50.00, 55.00", None)):
        r = probe_record(*args)
        assert r.returncode == 0 and f"  heaps {heaps}\n" in r.stdout, (args, r.stdout, r.stderr)
        assert (f"not in the mean: {lumps})" in r.stdout) if lumps else "columns partly stood" not in r.stdout, r.stdout
    assert "lumps judged here at 3 or more of a run's flanks steeper than 70 deg" in r.stdout
    assert record.read_bytes() == before
    r = probe_record("--lump-flanks", "0")
    assert r.returncode == 2 and "--lump-flanks 0: give a count of flanks of at least 1" in r.stderr, r.stderr


def test_fill_covariates_finds_a_covariate_that_drives_the_angle(tmp_path):
    """benchmarks/fill_covariates.py: heaps whose angle follows the fill height (40 + 500 (h -
    0.17) deg, +-0.3 deg) and not the sphere count give r near +1 for the fill height and near 0
    for the spheres, within probes whose means differ by 10 deg; a partly standing lump and a
    heap without its folder are left out; too few heaps are refused with a message."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    rng = np.random.default_rng(5)
    rows, runs = [], tmp_path / "runs"
    for probe, shift in (("pa", 0.0), ("pb", 10.0)):
        for seed in range(1, 9):
            fill = 0.17 + rng.uniform(-0.005, 0.005)
            angle = 40.0 + shift + 500.0 * (fill - 0.17) + rng.normal(0.0, 0.3)
            rows.append({"probe": probe, "run": f"seed{seed}", "seed": seed, "fidelity": "standard", "status": "ok",
                         "angle_deg": angle, "partly_standing": seed == 8})
            if seed == 7 and probe == "pb":
                continue  # its folder is gone
            (runs / probe / f"seed{seed}").mkdir(parents=True)
            (runs / probe / f"seed{seed}" / "result.json").write_text(json.dumps({
                "n_particles": int(rng.integers(18000, 19000)), "phases": {"settled": {"top": 0.2 + rng.normal(0, 0.01)}},
                "bulk": {"straw_mass_kg": 0.045 + rng.normal(0, 0.001), "fill_height_m": fill,
                         "bulk_density_kg_m3": 41.0 + rng.normal(0, 1.0)}}))
    record = _write_record(tmp_path / "rec.csv", rows)
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "fill_covariates.py"
    r = subprocess.run([sys.executable, str(script), "--record", str(record), "--runs", str(runs)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "13 heaps of 2 probes with >= 3 heaps (1 recorded heaps without their run folder or its fill left out)" \
        in r.stdout
    lines = {line.split("  r = ")[0].strip(): line for line in r.stdout.splitlines() if "  r = " in line}
    fill = float(lines["fill height (m)"].split("r = ")[1].split()[0])
    spheres = float(lines["spheres after the strike-off"].split("r = ")[1].split()[0])
    assert fill > 0.95 and abs(spheres) < 0.7, r.stdout
    adjusted = float(r.stdout.split("(adjusted ")[1].split(")")[0])
    assert adjusted > 0.9, r.stdout
    r = subprocess.run([sys.executable, str(script), "--record", str(record), "--runs", str(runs), "--min-heaps", "9"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "0 heaps in 0 probes leave 0 degrees of freedom beyond the probes' means, " \
        "fewer than the 7 the 5 covariates need" in r.stderr \
        and "Traceback" not in r.stderr, r.stderr

class _Html(HTMLParser):
    def __init__(self):
        super().__init__()
        self.h2, self.imgs, self.tables, self.stack = [], [], 0, []

    def handle_starttag(self, tag, attrs):
        if tag not in ("img", "meta", "br"):  # void elements have no end tag
            self.stack.append(tag)
        if tag == "img":
            self.imgs.append(dict(attrs)["src"])
        self.tables += tag == "table"

    def handle_endtag(self, tag):
        assert self.stack and self.stack[-1] == tag, f"</{tag}> closes <{self.stack[-1:]}>"
        self.stack.pop()

    def handle_data(self, data):
        if self.stack and self.stack[-1] == "h2":
            self.h2.append(data.strip())


def test_html_report_is_well_formed_and_says_what_the_markdown_says(config, tmp_path):
    from strawcal.report import write_report
    from strawcal.stages.ccd import run_ccd
    from strawcal.stages.pb import run_pb
    from strawcal.stages.psobp import run_pso_bp

    d = tmp_path / "camp"
    run_pb(config, d / "pb", responses=PAPER / "table6_pb.csv", coded=True)
    run_ccd(config, d / "ccd", responses=PAPER / "table10_ccd.csv", coded=True, factors=["C", "E", "G"])
    run_pso_bp(config, d / "pso-bp", ccd_dir=d / "ccd")
    md = write_report(config, d).read_text()
    html = (d / "report" / "report.html").read_text()
    p = _Html()
    p.feed(html.split("<body>", 1)[1].rsplit("</body>", 1)[0])
    assert p.stack == []
    assert p.h2 == ["Result", "Inputs", "Plackett-Burman screening", "Steepest ascent", "Central composite design",
                    "Surrogates: RSM, PSO-BP, Gaussian process", "Verification", "Bayesian optimisation",
                    "Multi-fidelity calibration", "Failed runs"]
    assert all((d / "report" / src).is_file() for src in p.imgs) and len(p.imgs) >= 8
    assert p.tables == sum(line.startswith("|---") for line in md.splitlines()) and p.tables >= 5
    import html as html_lib
    assert "p &lt; 0.1" in html  # text is escaped, not pasted into the markup
    text = html_lib.unescape(html).lower()
    for sentence in ("Significant at p < 0.1: C, G, E", "stationary point", "one-standard-error rule"):
        assert sentence.lower() in md.lower() and sentence.lower() in text
    assert "rotatable, alpha 1.6818 (from the data)" in md


def test_status_says_how_far_each_unfinished_run_has_got(tmp_path):
    """``strawcal status`` reads an unfinished run's log: the last deck phase and step it shows."""
    from strawcal.status import campaign_status, status_text
    runs = tmp_path / "camp" / "runs"
    for name, log in (("a1", "    Step    Atoms           vrms            top\n    1750    2000   0.1   0.4\n"
                             "Loop time of 1 on 1 procs for 1750 steps\nSTRAWCAL phase=settled step=1750 vrms=0.01\n"
                             "    Step    Atoms           vrms            top\n    3500    1900   0.2   0.3\n"
                             "    5250    1900   0.2"),  # the last row half-written
                      ("b2", None)):
        (runs / name).mkdir(parents=True)
        (runs / name / "in.repose").write_text("")
        if log is not None:
            (runs / name / "log.liggghts").write_text(log)
    st = campaign_status(tmp_path / "camp")
    where = {rid: w for rid, _, w in st.unfinished}
    assert where == {"runs/a1": "past settled, step 3500", "runs/b2": ""}
    text = status_text(st)
    assert "runs/a1 (" in text and "; past settled, step 3500)" in text and "left unfinished" in text


def test_fill_share_sums_the_loop_times_up_to_the_settled_fill(tmp_path):
    """benchmarks/fill_share.py: of a log with loop lines of 3 s / 300 steps and 1 s / 100 steps
    before its settled fill and 4 s / 600 steps after it, the fill is 40 % of the steps and 50 %
    of the loop time; the echoed print command is not the phase; blown-up attempts and a run still
    going are left out; a folder with no finished, settled fill is refused."""
    import subprocess
    import sys
    from pathlib import Path

    def log(folder, lines, finished=True):
        folder.mkdir(parents=True)
        (folder / "log.liggghts").write_text("\n".join(lines) + "\n")
        if finished:
            (folder / "result.json").write_text("{}")

    loop = "Loop time of {} on 1 procs for {} steps with 21084 atoms"
    log(tmp_path / "p" / "seed1", [loop.format(3.0, 300), loop.format(1.0, 100),
                                   "STRAWCAL phase=settled step=400 vrms=0.004", loop.format(4.0, 600),
                                   'print "STRAWCAL phase=settled step=${nstep}"', "STRAWCAL phase=done step=1000"])
    for kept in ("blown_up", "blown_up_fill"):
        log(tmp_path / "p" / "seed1" / kept, [loop.format(1.0, 10), "STRAWCAL phase=settled step=10"], False)
    log(tmp_path / "p" / "seed2", [loop.format(1.0, 10), "STRAWCAL phase=settled step=10"], False)  # still going
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "fill_share.py"
    r = subprocess.run([sys.executable, str(script), str(tmp_path / "p")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "over 1 runs: the fill takes 40.0 % of the steps and 50.0 % of the loop time" in r.stdout, r.stdout
    log(tmp_path / "q" / "seed1", [loop.format(3.0, 300)])
    r = subprocess.run([sys.executable, str(script), str(tmp_path / "q")], capture_output=True, text=True)
    assert r.returncode == 1 and "no finished run with a settled fill" in r.stderr
