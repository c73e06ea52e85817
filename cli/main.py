"""`strawcal` command line: parse, call one library function, say where results went.

Every StrawcalError becomes a one-line message on stderr and its exit code; nothing here
computes anything.
"""

from __future__ import annotations

import functools
import json
import sys
from pathlib import Path

import click

from strawcal.errors import ConfigError, StrawcalError

EPILOG = """\b
Examples:
  strawcal simulate --fidelity tiny --out runs/try1
  strawcal simulate --set rolling_friction_straw_straw=0.25 --set G=0.02 --out runs/try2
  strawcal measure photo.jpg --mm-per-px 0.2 --overlay overlay.png --json
  strawcal run-pb --responses table6_pb.csv --coded --out runs/pb
  strawcal campaign --fidelity quick --name demo
"""


def handle_errors(fn):
    """Map domain errors to a message and an exit code in one place."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except StrawcalError as exc:
            click.echo(f"strawcal: error: {exc}", err=True)
            sys.exit(exc.exit_code)
        except KeyboardInterrupt:
            click.echo("strawcal: interrupted; finished runs are kept, rerun to resume.", err=True)
            sys.exit(130)
    return wrapper


def parse_sets(values: tuple[str, ...]) -> tuple[dict[str, float], dict[str, object]]:
    """Split --set NAME=VALUE into contact parameters (by name or code) and config keys."""
    from strawcal.config import parse_value
    from strawcal.space import ParameterSpace

    params, overrides = {}, {}
    known = {n for n in ParameterSpace.KNOWN} | {c for c, _, _ in ParameterSpace.KNOWN.values()}
    for item in values:
        if "=" not in item:
            raise ConfigError(f"--set {item!r} must look like NAME=VALUE, e.g. --set G=0.03")
        key, raw = item.split("=", 1)
        key = key.strip()
        value = parse_value(raw.strip())
        if key in known:
            params[key] = value
        elif "." in key:
            overrides[key] = value
        else:
            import difflib
            close = difflib.get_close_matches(key, sorted(known), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ConfigError(f"--set {key}: unknown parameter{hint}; use a contact parameter "
                              "(A-G or its name) or a dotted config key like apparatus.lift_speed_m_s")
    return params, overrides


config_option = click.option("--config", "config_path", type=click.Path(dir_okay=False),
                             default=None, help="TOML config (default: embedded wheat straw).")
set_option = click.option("--set", "sets", multiple=True, metavar="NAME=VALUE",
                          help="Override a contact parameter (A-G or name) or a dotted config key.")
fidelity_option = click.option("--fidelity", default="quick", show_default=True,
                               help="Fidelity profile: tiny, quick, standard or one from the config.")
seed_option = click.option("--seed", type=int, default=None, help="Seed (default: the config's).")
out_option = click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
                          help="Output directory.")


def load(config_path, overrides=None):
    from strawcal.config import load_config
    return load_config(config_path, overrides or {})


@click.group(epilog=EPILOG, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="strawcal")
def main():
    """Calibrate DEM contact parameters of straw against a measured angle of repose."""


@main.command()
@config_option
@set_option
@fidelity_option
@seed_option
@out_option
@click.option("--no-views", is_flag=True, help="Skip the rendered silhouettes (profile angle only).")
@click.option("--json", "as_json", is_flag=True, help="Print result.json to stdout.")
@handle_errors
def simulate(config_path, sets, fidelity, seed, out_dir, no_views, as_json):
    """Run one cylinder-lifting repose test on real LIGGGHTS."""
    from strawcal.simulate import simulate as run_one

    params, overrides = parse_sets(sets)
    cfg = load(config_path, overrides)
    seed = cfg.campaign.seed if seed is None else seed
    out = Path(out_dir) if out_dir else Path("runs") / "simulate" / f"{fidelity}-seed{seed}"
    res = run_one(cfg, params, seed=seed, fidelity=fidelity, out_dir=out, render_views=not no_views)
    if as_json:
        click.echo(json.dumps(res.to_json(), indent=2, sort_keys=True))
    angle = f"{res.angle_deg:.2f} +- {res.angle_sd_deg:.2f} deg ({res.angle_method})" \
        if res.angle_deg is not None else "no angle"
    click.echo(f"{res.status}: {angle}; {res.n_particles or 0} spheres, "
               f"{res.wall_time_s or 0:.1f} s wall; results in {out}/result.json", err=as_json)
    if res.status != "ok":
        click.echo(f"reason: {res.reason}", err=True)
        sys.exit(0 if res.status == "standing" else 3)


if __name__ == "__main__":  # pragma: no cover
    main()
