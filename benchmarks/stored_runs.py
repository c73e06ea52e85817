"""What a campaign's run store holds, point by point, while or after it runs.

Groups the finished runs under ``runs/<campaign>/runs/`` by fidelity and parameter point and
prints per group the runs by status, the angle's mean +- sd over the seeds with its 95 % CI,
how much one photo of one of its heaps would scatter (a view's two flanks, over seeds and
azimuths: what a target measured on few photos of the physical test is exposed to),
the equivalence verdict against the config's target (``strawcal.verdict``), the LIGGGHTS
wall time per run and the fills' bulk density. Runs with at least two silhouette flanks
steeper than 70 degrees (``strawcal.verdict.partly_standing``: a pile that partly stands,
with a wall beside a slope) are listed with their flanks; the verdict leaves them out of the
mean and counts them, as it does standing columns. Reads
result.json files only, so it can watch a running campaign, for
example a verification at standard that has not ended yet. The folder is a campaign (its
runs in ``runs/*/``) or a folder of ``strawcal simulate --out`` folders (``*/result.json``).
A run that simulated something else than the config says (another lift speed, contact law,
particle model, fidelity setting or particle density in "particle" mode: result.json's
``inputs``) forms a point of its own, labelled with what differs (``strawcal simulate --set``
probes). Runs stored before result.json recorded its inputs are compared by their deck
(``in.repose`` beside the result): lift speed, rolling-friction model and ``tangential_reduce``.
A run recorded ok whose log shows a blow-up by today's rules (``strawcal.runner.stored_instability``:
stored before strawcal counted lost spheres) counts as unstable here, and is listed at the end;
the store itself is not changed (a campaign that reuses the run records it so).
Several folders are read as one store. Where runs of one fidelity and parameter point
simulated different inputs (a ``--set`` probe beside the plain runs), each such group's
heaps are compared with those of the group closest to the config (fewest differences, then
most runs): the difference of the mean angles with its Welch 95 % CI
(``scipy.stats.ttest_ind(equal_var=False)``), for example a timestep probe against the
default step. Usage:

    python benchmarks/stored_runs.py runs/wheat_straw_standard [MORE_FOLDERS ...] [--config F]
        [--fidelity standard] [--min-runs 2]
"""

import argparse
import functools
import json
import statistics
from collections import defaultdict
from pathlib import Path

from scipy import stats

from strawcal.config import load_config
from strawcal.deck import run_inputs
from strawcal.errors import InputError, StrawcalError
from strawcal.geometric import wall_flanks
from strawcal.runner import LOG_NAME, stored_instability
from strawcal.store import FINISHED_OK, json_safe, stored_results
from strawcal.verdict import equivalence_verdict, heap_angles, partly_standing, verdict_of_runs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("campaign", type=Path, nargs="+", help="campaign folders or folders of simulate outputs")
    ap.add_argument("--config", default=None, help="the campaign's config (default: the embedded one)")
    ap.add_argument("--fidelity", default=None, help="only this fidelity")
    ap.add_argument("--min-runs", type=int, default=1, help="only points with at least this many runs")
    a = ap.parse_args()
    cfg = load_config(a.config)
    try:
        files = stored_results(a.campaign)
    except InputError as exc:
        ap.error(str(exc))
    groups: dict[tuple, list[dict]] = defaultdict(list)
    blown: list[tuple[Path, str]] = []
    for f in files:
        r = json.loads(f.read_text())
        if a.fidelity and r["fidelity"] != a.fidelity:
            continue
        if r["status"] in FINISHED_OK and (why := stored_instability(f.parent / LOG_NAME)) is not None:
            blown.append((f.parent, why))
            r = {**r, "status": "unstable", "angle_deg": None}
        point = tuple(sorted((k, round(v, 6)) for k, v in r["parameters"].items()))
        groups[(r["fidelity"], point, input_differences(r, f.parent, cfg))].append(r)
    defaults = {k: round(v, 6) for k, v in cfg.space.defaults().items()}
    tol = cfg.campaign.target_angle_deg * cfg.campaign.tolerance_percent / 100
    for (fid, point, differences), runs in sorted(groups.items(), key=lambda g: (g[0][0], -len(g[1]))):
        if len(runs) < a.min_runs:
            continue
        changed = ", ".join(f"{k}={v:g}" for k, v in point if defaults.get(k) != v) or "the defaults"
        changed += "".join(f", {d}" for d in differences)
        angles = [r["angle_deg"] for r in runs if r["status"] == "ok" and r.get("angle_deg") is not None]
        heaps = [r for r in runs if r["status"] == "ok" and r.get("angle_deg") is not None and not partly_standing(r)]
        walls = [r["wall_time_s"] for r in runs if r.get("wall_time_s")]
        status = ", ".join(f"{s} {sum(r['status'] == s for r in runs)}" for s in sorted({r["status"] for r in runs}))
        wall = f"; wall per run {min(walls):.0f}-{max(walls):.0f} s" if walls else ""
        bulk = [r["bulk_density_kg_m3"] for r in runs if r.get("bulk_density_kg_m3")]
        fill = f"; fill {min(bulk):.2f}-{max(bulk):.2f} kg/m3" if bulk else ""
        print(f"{fid} at {changed}: {len(runs)} runs ({status}){wall}{fill}")
        if len(angles) >= 2:
            print("  " + verdict_of_runs(runs, cfg.target(), tol).sentence())
        elif angles:
            print(f"  {angles[0]:.2f} deg (n = 1)")
        if len(angles) > 1:
            print(f"  angles: {', '.join(f'{x:.2f}' for x in angles)}; sd {statistics.stdev(angles):.2f} deg")
            if photos := _photo_spread(heaps):
                print("  " + photos)
        walled = [r for r in runs if partly_standing(r)]
        if walled:
            print(f"  partly standing (2 or more flanks above 70 deg): {len(walled)} of {len(angles)} runs "
                  "with an angle, at " + ", ".join(f"{r['angle_deg']:.2f} deg ({wall_flanks(r.get('image'))[0]} of "
                                                  f"{r['image'].get('n_flanks', '?')} flanks)" for r in walled))
            if len(angles) >= 2:
                print("  with them in the mean, for comparison: "
                      + equivalence_verdict(angles, cfg.target(), tol).sentence())
    for line in _compared(groups, defaults, a.min_runs):
        print(line)
    for run_dir, why in blown:
        print(f"recorded ok but blew up, counted unstable above: {run_dir}: {why}")


def _photo_spread(heaps: list[dict]) -> str:
    """How much one photo of one heap scatters, from the stored silhouettes of heaps at one
    point: the sd of a view's mean flank (a side photo sees two flanks) and of one flank, over
    all views of all heaps, so seed and azimuth both count. "" without two heaps with views."""
    views = [[v for v in (r.get("image") or {}).get("views") or [] if "left_deg" in v] for r in heaps]
    views = [vs for vs in views if vs]
    if len(views) < 2:
        return ""
    photos = [(v["left_deg"] + v["right_deg"]) / 2 for vs in views for v in vs]
    flanks = [v[side] for vs in views for v in vs for side in ("left_deg", "right_deg")]
    return (f"one photo of one heap (a view's two flanks): sd {statistics.stdev(photos):.2f} deg over "
            f"{len(photos)} views of {len(views)} heaps; one flank: sd {statistics.stdev(flanks):.2f} deg")


def _compared(groups: dict[tuple, list[dict]], defaults: dict, min_runs: int) -> list[str]:
    """Lines comparing, at each fidelity and point, every group of other inputs that has two
    heaps or more with the group closest to the config: what differs, the shift of the mean
    heap angle and its Welch 95 % CI."""
    lines = []
    at_point: dict[tuple, list[tuple[tuple, list[float]]]] = defaultdict(list)
    for (fid, point, differences), runs in groups.items():
        if len(runs) >= min_runs and len(angles := heap_angles(runs)) >= 2:
            at_point[(fid, point)].append((differences, angles))
    for (fid, point), found in sorted(at_point.items()):
        if len(found) < 2:
            continue
        ref_diffs, ref = min(found, key=lambda g: (len(g[0]), -len(g[1])))
        where = ", ".join(f"{k}={v:g}" for k, v in point if defaults.get(k) != v) or "the defaults"
        lines.append(f"{fid} at {where}, heaps against those with the fewest differences from the config "
                     f"(n = {len(ref)}, {statistics.fmean(ref):.2f} deg):")
        for differences, angles in found:
            if differences == ref_diffs:
                continue
            other = ", ".join(d for d in differences if d not in ref_diffs) or "no other input"
            instead = [d for d in ref_diffs if d not in differences]
            test = stats.ttest_ind(angles, ref, equal_var=False)
            ci = test.confidence_interval(0.95)
            lines.append(f"  {other}{' instead of ' + ', '.join(instead) if instead else ''}: "
                         f"{statistics.fmean(angles) - statistics.fmean(ref):+.2f} deg (n = {len(angles)}, "
                         f"Welch 95 % CI {ci.low:+.2f} to {ci.high:+.2f} deg)")
    return lines


def input_differences(run: dict, run_dir: Path, cfg) -> tuple[str, ...]:
    """What the run simulated otherwise than the config says, as "key value (not value)":
    from result.json's ``inputs`` (every config value that shapes a run), or, for a run
    stored before it recorded them, from its deck (lift speed and contact law only). A key
    its record lacks is an option added since: the run had it at its embedded default, the
    neutral value under which older runs keep their ids."""
    if not run.get("inputs"):
        return _deck_differences(run_dir / "in.repose", cfg)
    want = _recorded(cfg, run["fidelity"])
    if want is None:  # a fidelity the config does not define: nothing to compare with
        return ()
    got = (_recorded(_embedded(), run["fidelity"]) or {}) | _flat(run["inputs"])
    matched = got.get("straw.density_mode") == want.get("straw.density_mode") == "bulk-matched"
    return tuple(f"{k} {got.get(k, 'unset')} (not {want.get(k, 'unset')})" for k in sorted(got.keys() | want.keys())
                 if got.get(k) != want.get(k) and not (matched and k == "straw.density_kg_m3"))


def _recorded(cfg, fidelity: str) -> dict | None:
    """A config's ``inputs`` for a fidelity as result.json stores them (json_safe: lists for
    tuples), flattened to dotted keys; None where the config has no such fidelity."""
    try:
        return _flat(json_safe(run_inputs(cfg, fidelity)))
    except StrawcalError:
        return None


@functools.cache
def _embedded():
    return load_config()


def _flat(tree: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in tree.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
    return out


def _deck_differences(deck: Path, cfg) -> tuple[str, ...]:
    """From a run's deck: a lift speed, rolling-friction model or ``tangential_reduce``
    setting other than the config's; () where the deck is not there."""
    facts = {}
    try:
        for line in deck.read_text().splitlines():
            words = line.split()
            if words[:1] == ["fix"] and "move/mesh" in words and "linear" in words:
                facts["lift"] = float(words[-1])
            if words[:1] == ["pair_style"]:
                facts |= {k: words[i + 1] for i, k in enumerate(words[:-1])
                          if k in ("rolling_friction", "tangential_reduce")}
    except (OSError, ValueError):
        pass
    lift = cfg.apparatus.lift_speed_m_s
    contact = {"rolling_friction": cfg.contact.rolling_friction_model,
               "tangential_reduce": "on" if cfg.contact.tangential_reduce else "off"}
    out = [f"lifted at {facts['lift']:g} m/s (not {lift:g})"] if abs(facts.get("lift", lift) - lift) > 1e-9 else []
    return tuple(out + [f"{k} {facts[k]} (not {v})" for k, v in contact.items() if facts.get(k, v) != v])


if __name__ == "__main__":
    main()
