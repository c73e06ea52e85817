from importlib.resources import files

import pandas as pd
import pytest
from click.testing import CliRunner
from strawcal_cli.main import main

from strawcal.config import load_config
from strawcal.errors import ConfigError


def test_default_config_is_the_papers_wheat_straw(config):
    assert config.straw.density_kg_m3 == 45.82
    assert config.straw.youngs_modulus_pa == pytest.approx(2.6e6)
    assert config.steel.youngs_modulus_pa == pytest.approx(195e9)
    assert config.apparatus.cylinder_inner_diameter_mm == 90
    assert config.space.codes == list("ABCDEFG")
    assert config.space.factor("C").default == 0.18  # measured, section 2.2.4
    assert sum(c.mass_percent for c in config.particles.classes) == pytest.approx(100)


def test_unknown_key_gets_a_suggestion():
    with pytest.raises(ConfigError, match=r"unknown key apparatus.lift_sped_m_s \(did you mean 'lift_speed_m_s'\?\)"):
        load_config(overrides={"apparatus.lift_sped_m_s": 0.5})


def test_out_of_range_and_non_numeric_values_are_named():
    with pytest.raises(ConfigError, match=r"material.straw.poisson_ratio = 0.7 is out of range"):
        load_config(overrides={"material.straw.poisson_ratio": 0.7})
    with pytest.raises(ConfigError, match=r"apparatus.lift_speed_m_s = 'fast' is not a number"):
        load_config(overrides={"apparatus.lift_speed_m_s": "fast"})


def test_injection_in_a_config_file_is_rejected_before_any_file(tmp_path):
    text = (load_config.__globals__["default_config_text"]()
            .replace("lift_speed_m_s = 0.6", 'lift_speed_m_s = "0.6\\nshell rm -rf /"'))
    cfg = tmp_path / "evil.toml"
    cfg.write_text(text)
    out = tmp_path / "run"
    r = CliRunner().invoke(main, ["simulate", "--config", str(cfg), "--out", str(out)])
    assert r.exit_code == 2
    assert "apparatus.lift_speed_m_s = '0.6\\nshell rm -rf /' is not a number" in r.output
    assert not out.exists()


def test_injection_through_set_is_rejected(tmp_path):
    out = tmp_path / "run"
    r = CliRunner().invoke(main, ["simulate", "--set", 'C="0.2\nshell touch x"', "--out", str(out)])
    assert r.exit_code == 2, r.output
    assert "rolling_friction_straw_straw" in r.output and "not a finite number" in r.output
    assert not out.exists()


def test_out_of_range_parameter_via_cli(tmp_path):
    r = CliRunner().invoke(main, ["simulate", "--set", "restitution_straw_straw=1.5",
                                  "--out", str(tmp_path / "x")])
    assert r.exit_code == 2
    assert "restitution_straw_straw = 1.5 is outside the admissible range (0.05, 1.0]" in r.output
    assert "Traceback" not in r.output


def test_a_restitution_liggghts_refuses_is_refused_before_any_run(tmp_path):
    # LIGGGHTS stops with "0.05 < coefficientRestitution <= 1 required"
    for value in ("0", "0.05"):
        r = CliRunner().invoke(main, ["simulate", "--set", f"A={value}", "--fidelity", "tiny",
                                      "--out", str(tmp_path / "x")])
        assert r.exit_code == 2, r.output
        assert f"restitution_straw_straw = {value} is outside the admissible range (0.05, 1.0]" \
            in r.output
        assert not (tmp_path / "x").exists()


def test_unknown_parameter_via_cli(tmp_path):
    r = CliRunner().invoke(main, ["simulate", "--set", "rolling_friction=0.2", "--out", str(tmp_path)])
    assert r.exit_code == 2
    assert "unknown parameter" in r.output


def test_missing_config_file():
    r = CliRunner().invoke(main, ["simulate", "--config", "/nonexistent.toml"])
    assert r.exit_code == 2
    assert "does not exist" in r.output


def test_class_shares_must_add_up():
    with pytest.raises(ConfigError, match="adds up to"):
        load_config(overrides={"particles.classes": [
            {"name": "a", "mean_length_mm": 10, "mass_percent": 50}]})


def test_a_bend_without_straws_is_refused_not_ignored():
    with pytest.raises(ConfigError, match=r"curvature_deg = 30 bends straw chains.*set curvature_deg = 0"):
        load_config(overrides={"particles.model": "spheres", "particles.curvature_deg": 30.0})
    assert load_config(overrides={"particles.model": "spheres"}).particles.curvature_deg == 0


def test_table5_corner_config_sets_a_to_f_at_table5s_steep_corner():
    """The shipped corner config: restitutions at Table 5's lows, frictions at its highs, the
    rest (G, ranges, material, apparatus) as the embedded default."""
    t5 = pd.read_csv(files("strawcal") / "data" / "paper" / "table5_pb_factors.csv").set_index("code")
    corner = load_config(str(files("strawcal") / "configs" / "table5_corner.toml"))
    base = load_config()
    assert corner.campaign.name == "table5_corner"
    for code in "ABCDEF":
        end = "low" if code in "AD" else "high"
        assert corner.space.factor(code).default == t5.loc[code, end], code
        assert (corner.space.factor(code).low, corner.space.factor(code).high) == \
            (base.space.factor(code).low, base.space.factor(code).high)
    assert corner.space.factor("G") == base.space.factor("G")
    assert corner.straw == base.straw and corner.apparatus == base.apparatus
