"""The bulk-density weighing (strawcal.bulk) on arrangements of known volume, and the config
rules of the density modes."""

import math

import numpy as np
import pytest

from strawcal.bulk import bulk_density, fill_level, union_volume_inside
from strawcal.config import load_config
from strawcal.errors import ConfigError

R = 0.002
V = 4.0 / 3.0 * math.pi * R**3


def test_separate_spheres_have_their_own_volume():
    x = np.array([0.0, 0.01, -0.01, 0.0])
    y = np.array([0.0, 0.0, 0.0, 0.01])
    z = np.full(4, 0.01)
    v = union_volume_inside(x, y, z, np.full(4, R), 0.05, 0.05)
    assert v == pytest.approx(4 * V, rel=0.01)


def test_overlapping_spheres_count_their_lens_once():
    d = 0.6 * 2 * R  # the straw chains' pitch
    lens = math.pi * (4 * R + d) * (2 * R - d) ** 2 / 12.0
    v = union_volume_inside(np.array([0.0, d]), np.zeros(2), np.full(2, 0.01), np.full(2, R), 0.05, 0.05)
    assert v == pytest.approx(2 * V - lens, rel=0.01)
    assert v < 2 * V - lens / 2  # the overlap is not counted twice


def test_the_cylinder_and_the_fill_height_clip_the_spheres():
    # a sphere cut through its centre by the top plane counts half; one outside counts nothing
    v = union_volume_inside(np.array([0.0, 0.2]), np.zeros(2), np.array([0.01, 0.005]),
                            np.full(2, R), 0.05, 0.01)
    assert v == pytest.approx(V / 2, rel=0.02)


def test_a_full_container_is_weighed_to_the_strike_height():
    # a simple cubic lattice of spheres filling a 20 x 40 mm cylinder: solid fraction pi/6
    a = 2 * R
    g = np.arange(-0.02 + R, 0.02, a)
    zz = np.arange(R, 0.04, a)
    x, y, z = (c.ravel() for c in np.meshgrid(g, g, zz, indexing="ij"))
    keep = np.hypot(x, y) <= 0.02 - R
    x, y, z = x[keep], y[keep], z[keep]
    r = np.full(len(x), R)
    assert fill_level(x, y, z, r, 0.02) == pytest.approx(0.04, rel=0.01)
    b = bulk_density(x, y, z, r, particle_density_kg_m3=100.0, cylinder_radius_m=0.02,
                     strike_height_m=0.04)
    assert b.full_to_brim and b.fill_height_m == pytest.approx(0.04, rel=0.01)
    # lattice spheres inside R - r only: a little less than pi/6 near the wall
    assert 0.40 < b.solid_fraction < math.pi / 6
    assert b.bulk_density_kg_m3 == pytest.approx(100.0 * b.solid_fraction)
    # half the fill: weighed to its own level, not to the cylinder's height
    half = z < 0.02
    h = bulk_density(x[half], y[half], z[half], r[half], particle_density_kg_m3=100.0,
                     cylinder_radius_m=0.02, strike_height_m=0.04)
    assert not h.full_to_brim and h.fill_height_m == pytest.approx(0.02, rel=0.01)
    assert h.solid_fraction == pytest.approx(b.solid_fraction, rel=0.03)


def test_density_modes_are_checked():
    assert load_config().straw.density_mode == "bulk-matched"
    assert load_config().straw.bulk_density_kg_m3 == 45.82
    with pytest.raises(ConfigError, match="needs the measured bulk density"):
        load_config(overrides={"material.straw.bulk_density_kg_m3": 0.0})
    with pytest.raises(ConfigError, match="steel is solid"):
        load_config(overrides={"material.steel.density_mode": "bulk-matched"})
    with pytest.raises(ConfigError, match="density_mode"):
        load_config(overrides={"material.straw.density_mode": "bulk"})


def test_cone_fit_and_silhouettes_read_a_cone_of_known_slope():
    import importlib.util
    from pathlib import Path

    from strawcal.geometric import cone_angle
    from strawcal.render import measure_views

    spec = importlib.util.spec_from_file_location(
        "noise_study", Path(__file__).resolve().parents[1] / "benchmarks" / "noise_study.py")
    noise = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(noise)
    snap = noise.synthetic_cone(40.0, 40 * R, R, np.random.default_rng(1))
    img = measure_views(snap, None, n_views=4)
    turned = measure_views(snap, None, n_views=4, azimuth_offset_deg=22.5)
    assert img["angle_deg"] == pytest.approx(40.0, abs=1.5)
    assert turned["angle_deg"] == pytest.approx(40.0, abs=1.5)
    assert [v["azimuth_deg"] for v in turned["views"]] == [22.5, 67.5, 112.5, 157.5]
    cone = cone_angle(snap["x"], snap["y"], snap["z"], snap["radius"])
    assert cone.angle_deg == pytest.approx(40.0, abs=3.0) and cone.r2 > 0.9


@pytest.mark.parametrize("args, needle", [
    (["--set", "G=0.1"], "runs at the default contact parameters"),
    (["--set", "material.straw.density_mode=bulk"], "density_mode"),
    (["--seeds", "0"], "both must be at least 1"),
    (["--rest", "2,x"], "give times in seconds after the lift"),
])
def test_noise_study_refuses_bad_options_before_any_run(tmp_path, args, needle):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "noise_study.py"
    r = subprocess.run([sys.executable, str(script), *args, "--out", str(tmp_path / "n")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and needle in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "n").exists()


def test_rest_differences_reads_the_committed_record_and_refuses_bad_options():
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    script, rec = root / "benchmarks" / "rest_differences.py", root / "benchmarks" / "records" / "standard_seed3.json"
    r = subprocess.run([sys.executable, str(script), str(rec), str(rec.with_name("standard_seed4.json")),
                        "--checkpoint", "2", "--given=-0.85,0.05"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "-0.19 +-  0.44 (n = 4), 95 % CI -0.89 to +0.52" in r.stdout  # the README's 10 s row
    for args, needle in ((["--checkpoint", "0", "--given=1,2"], "count from 1"),
                         ([str(rec), "--checkpoint", "3"], "no image angle at checkpoint 3"),
                         (["--given=1,x"], "separated by commas"), ([str(rec)], "at least two")):
        r = subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_jobs_throughput_refuses_a_bad_fidelity_or_seed_before_any_run():
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "jobs_throughput.py"
    for args, needle in ((["--fidelity", "nope"], "unknown fidelity 'nope'"), (["--seed", "-1"], "seed = -1"),
                         (["--window", "0"], "each must be positive")):
        r = subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr
