"""A lasting record of probe runs (``strawcal simulate --out PROBE/seedN``), with a summary
per probe and a forest plot of the probes against the target.

``runs/`` is not committed and does not outlive every machine, yet the case that no tested
setting reaches the target at standard rests on some fifty runs of 15-50 minutes each. This
keeps one CSV row per finished run (``benchmarks/records/standard_probes.csv``): the probe (its
folder's name), the seed, the status and reason, the image angle (re-rendered from the run's
``final.dump`` where older code stored the profile angle only), whether it partly stood
(``strawcal.verdict.partly_standing``) and with how many flanks steeper than 70 degrees, the
fill's and the particles' density, the wall time (both attempts' for a run the fidelity
option ``rescue_timestep_rayleigh_fraction`` ran again after a blow-up, or whose fill blew up
at ``fill_timestep_rayleigh_fraction`` and ran again at the run's step; its reason then says
so), the parameters off the embedded defaults
and the inputs off the embedded config (``stored_runs.py``'s comparison), the run id and the
LIGGGHTS version. Collecting a folder again replaces its rows run by run; rows of folders
that are gone stay. A run recorded ok whose log shows a blow-up by today's rules
(``strawcal.runner.stored_instability``) is recorded unstable.

From the whole record it prints per probe the runs by status, the heaps' mean +- sd with
their 95 % CI, the difference from the target and the equivalence verdict
(``strawcal.verdict.equivalence_verdict``: partly standing and standing columns counted,
not in the mean), how many heaps a 95 % CI half-width of ``--half-width`` would take at that
scatter (``strawcal.verdict.seeds_for_half_width``) and over the sd's own 95 % CI
(``strawcal.verdict.sd_ci95``), how many runs and hours that is at the probe's heap yield (a
column that stands or a run that blows up costs its time and gives no heap), how often a
column gave no heap and a run blew up (with Clopper-Pearson 95 % CIs), the probe's wall time
in all and per heap (the price of a step or a setting, its blow-ups and lumps paid), and with ``--plot`` draws
each recorded probe's heaps, their mean and 95 % CI beside the target and its tolerance (an
``A+B`` union named in a flag gets no row: its runs have their own).
``--compare`` prints the Welch difference of two probes' heaps, the ratio of their sds with
its F interval and how many heaps each probe needs for a ``--half-width`` interval on that
difference at their pooled sd; over the seeds that give a heap in both, the paired
difference and the Pearson r of their angles; the blow-up counts with Fisher's exact
test and, over the shared seeds, McNemar's; and the finished columns that gave no heap
(stood or partly stood) with Fisher's exact test; and the wall per run over the seeds that
ran without a blow-up in both, medians and the seeds' median ratio.
``--rescue-from PROBE RERUNS ...`` judges PROBE with each run that blew up replaced by its
seed's run in RERUNS (probes of the same parameters, at a smaller step, say): the verdict
PROBE would have had with the runner's rescue option on, so that the blow-ups' selection of
seeds can be told from the heaps. A probe named ``A+B`` in these or ``--trend`` is the union of probes A
and B, runs of one setting over different seeds, whose summary is printed first.
``--lump-flanks K`` judges every finished run with K or more steep flanks a lump instead of
strawcal's two (the record keeps strawcal's), to show how far a verdict hangs on that rule.

``--trend FACTOR PROBE PROBE ...`` fits a straight line (statsmodels OLS) to the heaps of
probes that differ in one factor only and prints the factor's values at which the line's
95 % confidence band holds the target: the direct runs' answer to "which value calibrates",
with its interval, and open where the band still holds the target at the probes' edge.
Partly standing lumps are left out as everywhere here, and their count is printed per
level, because a mean over heaps and lumps is not an angle a photo shows; so are the
pooled no-heap and blow-up counts of the probes it fits. Usage:

    python benchmarks/probe_record.py [FOLDERS ...] [--record benchmarks/records/standard_probes.csv]
        [--fidelity standard] [--config F] [--half-width 2] [--compare PROBE REFERENCE]
        [--rescue-from PROBE RERUNS ...] [--trend FACTOR PROBE PROBE ...] [--lump-flanks K]
        [--plot benchmarks/records/standard_probes.png]
        [--trend-plot PNG]
"""

import argparse
import csv
import json
import math
import statistics
import tempfile
from collections import Counter
from pathlib import Path

from stored_runs import input_differences

from strawcal.config import DEFAULT_FLANK_BAND, load_config
from strawcal.dump import read_dump
from strawcal.errors import InputError
from strawcal.geometric import wall_flanks
from strawcal.render import measure_views
from strawcal.runner import LOG_NAME, stored_instability
from strawcal.store import FINISHED_OK, stored_results
from strawcal.verdict import (
    PARTLY_STANDING_FLANKS,
    equivalence_verdict,
    partly_standing,
    sd_ci95,
    seeds_for_half_width,
)

HERE = Path(__file__).resolve().parent
RECORD = HERE / "records" / "standard_probes.csv"
COLUMNS = ("probe", "run", "seed", "fidelity", "status", "angle_deg", "angle_source", "partly_standing", "steep_flanks",
           "n_flanks", "bulk_density_kg_m3", "particle_density_kg_m3", "wall_time_s", "parameters",
           "inputs", "reason", "run_id", "liggghts_version")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", type=Path, nargs="*", help="probe folders (of `simulate --out` folders) to record")
    ap.add_argument("--record", type=Path, default=RECORD, help=f"the CSV (default: {RECORD.relative_to(HERE.parent)})")
    ap.add_argument("--fidelity", default="standard", help="only runs of this fidelity (default: standard)")
    ap.add_argument("--config", default=None, help="the target and tolerance from this config (default: embedded)")
    ap.add_argument("--half-width", type=float, default=2.0,
                    help="the 95 %% CI half-width (deg) whose cost in heaps is printed (default: 2, issue 14's goal)")
    ap.add_argument("--compare", nargs=2, metavar=("PROBE", "REFERENCE"), default=None,
                    help="print PROBE's heap mean minus REFERENCE's with its Welch 95 %% CI and, over "
                         "their shared seeds, the paired one; A+B names the union of probes A and B")
    ap.add_argument("--rescue-from", nargs="+", metavar="PROBE", default=None,
                    help="PROBE, then probes of the same parameters: PROBE's verdict with each run that blew up "
                         "replaced by its seed's run in the first of the others that did not")
    ap.add_argument("--trend", nargs="+", metavar="FACTOR_OR_PROBE", default=None,
                    help="FACTOR (name or code) and two or more probes that differ in it only: the line of "
                         "the heaps against it and its values whose 95 %% band holds the target")
    ap.add_argument("--lump-flanks", type=int, default=None, metavar="K",
                    help="judge a finished run with K or more flanks steeper than 70 deg a partly standing lump "
                         f"(default: strawcal's rule, {PARTLY_STANDING_FLANKS}): how far a verdict hangs on that "
                         "rule; the record keeps strawcal's")
    ap.add_argument("--plot", type=Path, default=None, help="write the forest plot here (PNG)")
    ap.add_argument("--trend-plot", type=Path, default=None, help="with --trend: draw the line and its band here (PNG)")
    a = ap.parse_args()
    if not (math.isfinite(a.half_width) and a.half_width > 0):
        ap.error(f"--half-width {a.half_width:g}: give a finite 95 % CI half-width in degrees above 0 (issue "
                 "14's goal is 2)")
    if a.lump_flanks is not None and a.lump_flanks < 1:
        ap.error(f"--lump-flanks {a.lump_flanks}: give a count of flanks of at least 1 (strawcal's rule is "
                 f"{PARTLY_STANDING_FLANKS})")
    for flag, out in (("--plot", a.plot), ("--trend-plot", a.trend_plot)):
        if out is not None and (why := _unwritable(out)):
            ap.error(f"{flag} {out}: {why}; give a PNG path in a folder you can write")
    cfg = load_config(a.config)
    embedded = load_config()
    try:
        rows = read_record(a.record)
        fresh = [_row(f, embedded) for f in stored_results(a.folders)] if a.folders else []
    except InputError as exc:
        ap.error(str(exc))
    fresh = [r for r in fresh if r["fidelity"] == a.fidelity]
    if a.folders:
        replaced = {(r["probe"], r["run"]) for r in fresh}
        rows = sorted([r for r in rows if (r["probe"], r["run"]) not in replaced] + fresh,
                      key=lambda r: (r["probe"], _seed_key(r)))
        _write(a.record, rows)
        print(f"recorded {len(fresh)} runs of {len(a.folders)} folders in {a.record} ({len(rows)} rows in all)")
    if a.lump_flanks is not None:
        rows = [{**r, "partly_standing": r["status"] == "ok" and r["angle_deg"] is not None
                 and int(r["steep_flanks"]) >= a.lump_flanks} if r["steep_flanks"] else r for r in rows]
        print(f"lumps judged here at {a.lump_flanks} or more of a run's flanks steeper than 70 deg "
              f"(strawcal's rule, and the record's: {PARTLY_STANDING_FLANKS})")
    target, tol = cfg.target(), cfg.campaign.target_angle_deg * cfg.campaign.tolerance_percent / 100
    probes = by_probe([r for r in rows if r["fidelity"] == a.fidelity])
    recorded = list(probes)  # the plot's rows: the unions added below are the flags' business only
    for probe, runs in probes.items():
        print(_summary(probe, runs, target, tol, a.half_width))
    for flag, names in (("--compare", a.compare), ("--rescue-from", a.rescue_from), ("--trend", (a.trend or [])[1:])):
        try:
            for name in dict.fromkeys(n for n in names or () if "+" in n and n not in probes):
                probes[name] = _pooled(name, probes)
                print(_summary(name, probes[name], target, tol, a.half_width))
        except InputError as exc:
            ap.error(f"{flag}: {exc}")
    if a.compare:
        try:
            _known(a.compare, probes)
        except InputError as exc:
            ap.error(f"--compare: {exc}")
        print(_compared(*(heaps_of(probes[p]) for p in a.compare), *a.compare, a.half_width))
        print(_paired(*(probes[p] for p in a.compare), *a.compare))
        print(_blow_ups(*(probes[p] for p in a.compare), *a.compare))
        print(_no_heaps(*(probes[p] for p in a.compare), *a.compare))
        print(_walls(*(probes[p] for p in a.compare), *a.compare))
    if a.rescue_from:
        try:
            print(_rescued(a.rescue_from, probes, target, tol, a.half_width))
        except InputError as exc:
            ap.error(f"--rescue-from: {exc}")
    if a.trend_plot and not a.trend:
        ap.error("--trend-plot draws the line of --trend; give --trend FACTOR PROBE PROBE ... as well")
    if a.trend:
        try:
            trend = _trend(a.trend[0], a.trend[1:], probes, embedded)
        except InputError as exc:
            ap.error(f"--trend: {exc}")
        print(_trend_text(trend, target.angle_deg))
        if a.trend_plot:
            _trend_plot(trend, target.angle_deg, tol, a.fidelity, a.trend_plot)
            print(f"trend plot: {a.trend_plot}")
    if a.plot:
        _plot({p: probes[p] for p in recorded}, cfg.campaign.target_angle_deg, tol, target.ci95_deg(), a.fidelity, a.plot)
        print(f"plot: {a.plot}")


def _unwritable(out: Path) -> str | None:
    """Why a plot cannot be written at ``out`` (checked before any work, without making a
    folder that a later error would leave behind), else None."""
    if out.suffix.lower() != ".png":
        return "the plot is a PNG, so the name must end in .png"
    if out.is_dir():
        return "it is a folder"
    there = out.parent.absolute()
    while not there.exists():  # the nearest folder that is there: the plot's folders go in it
        there = there.parent
    if not there.is_dir():
        return f"{there} is a file, not a folder"
    try:
        tempfile.TemporaryFile(dir=there).close()
    except OSError as exc:
        return f"{there} is not writable ({exc.strerror})"
    return None


def _save(fig, out: Path, **kw) -> None:
    """Write a figure, making its folder (``_unwritable`` checked that it can be made)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, **kw)


def _row(result: Path, embedded) -> dict:
    """One run's record from its result.json (and its log, for blow-ups stored as ok); its
    parameters and inputs are compared with the ``embedded`` config."""
    r = json.loads(result.read_text())
    status, reason = r["status"], r.get("reason") or ""
    if status in FINISHED_OK and (why := stored_instability(result.parent / LOG_NAME)) is not None:
        status, reason = "unstable", f"recorded ok, blew up by today's rules: {why}"
    if (rescue := r.get("rescue")) and status in FINISHED_OK:  # ok at the rescue's step: say after what
        asked = r.get("inputs", {}).get("fidelity", {})
        fill = (f", its fill at {asked['fill_timestep_rayleigh_fraction']:g} having blown up,"
                if rescue["timestep_rayleigh_fraction"] == asked.get("timestep_rayleigh_fraction") else "")
        reason = (f"rescued at {rescue['timestep_rayleigh_fraction']:g} of the Rayleigh time{fill} after: "
                  + rescue["blown_up"]["reason"])
    off_default = {k: v for k, v in r["parameters"].items()
                   if abs(v - embedded.space.factor(k).default) > 1e-9}
    angle, image, source = r.get("angle_deg"), r.get("image"), "stored image"
    if status == "ok" and r.get("angle_method") != "image":
        angle, image, source = _image_angle(r, result.parent)
    steep, n_flanks = wall_flanks(image)[0], (image or {}).get("n_flanks")
    return {"probe": result.parent.parent.name, "run": result.parent.name, "seed": r.get("seed"),
            "fidelity": r["fidelity"], "status": status,
            "angle_deg": angle if status == "ok" else None, "angle_source": source if status == "ok" else "",
            "partly_standing": partly_standing({"status": status, "angle_deg": angle, "image": image}),
            "steep_flanks": steep,
            "n_flanks": n_flanks, "bulk_density_kg_m3": r.get("bulk_density_kg_m3"),
            "particle_density_kg_m3": r.get("particle_density_kg_m3"), "wall_time_s": r.get("wall_time_s"),
            "parameters": " ".join(f"{k}={v:g}" for k, v in sorted(off_default.items())),
            "inputs": "; ".join(input_differences(r, result.parent, embedded)),
            "reason": reason.split(" (log: ")[0], "run_id": r.get("run_id"),
            "liggghts_version": r.get("liggghts_version")}


def _image_angle(r: dict, run_dir: Path) -> tuple[float | None, dict | None, str]:
    """The image angle of a run stored with its profile angle only (older code), re-rendered
    from its final.dump as ``band_sensitivity.py`` does; (None, None, why) without a dump."""
    stored = f"stored as profile {r['angle_deg']:.2f} deg" if r.get("angle_deg") is not None else "no angle stored"
    dump = run_dir / "final.dump"
    if not dump.is_file():
        return None, None, f"profile only, no final.dump to render ({stored})"
    band = tuple(r.get("inputs", {}).get("flank_band") or DEFAULT_FLANK_BAND)
    image = measure_views(read_dump(dump), None, n_views=r["inputs"]["fidelity"]["n_views"], band=band)
    return image["angle_deg"], image, f"re-rendered from final.dump ({stored})"


def read_record(path: Path) -> list[dict]:
    """The record's rows, angles as floats (None where a run has none) and the partly standing
    flag as a bool; no rows where there is no record yet."""
    if not path.is_file():
        return []
    try:
        with path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            rows, columns = list(reader), reader.fieldnames
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"{path}: not a readable record ({exc})") from None
    if set(columns or ()) != set(COLUMNS):
        raise InputError(f"{path}: its columns are not a probe record's ({', '.join(COLUMNS)})")
    for r in rows:
        try:
            r["angle_deg"] = float(r["angle_deg"]) if r["angle_deg"] else None
        except ValueError:
            raise InputError(f"{path}: angle_deg {r['angle_deg']!r} of {r['probe']}/{r['run']} is no number") from None
        r["partly_standing"] = r["partly_standing"] == "True"
    return rows


def _write(path: Path, rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".csv.partial")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


def _seed_key(r: dict) -> tuple:
    return (int(r["seed"]) if str(r["seed"]).isdigit() else 1 << 40, r["run"])


def by_probe(rows: list[dict]) -> dict[str, list[dict]]:
    """The rows by probe, in the record's order."""
    probes: dict[str, list[dict]] = {}
    for r in rows:
        probes.setdefault(r["probe"], []).append(r)
    return probes


def is_heap(run: dict) -> bool:
    """A record row that is a heap: finished ok with an image angle, not partly standing."""
    return run["status"] == "ok" and run["angle_deg"] is not None and not run["partly_standing"]


def heaps_of(runs: list[dict]) -> list[float]:
    """The heap angles of a probe's runs (``is_heap``)."""
    return [r["angle_deg"] for r in runs if is_heap(r)]


def _verdict(runs: list[dict], target, tol: float):
    return equivalence_verdict(heaps_of(runs), target, tol, n_standing=sum(r["status"] == "standing" for r in runs),
                               partly_standing_deg=[r["angle_deg"] for r in runs if r["partly_standing"]])


def _summary(probe: str, runs: list[dict], target, tol: float, half_width: float, inputs: str | None = None) -> str:
    """A probe's runs by status, its heaps, verdict, cost to ``half_width`` and rates; its
    parameters and ``inputs`` (default: its last run's, off the embedded config)."""
    status = ", ".join(f"{s} {sum(r['status'] == s for r in runs)}" for s in sorted({r["status"] for r in runs}))
    head = f"{probe}: {len(runs)} runs ({status})"
    what = runs[-1]["parameters"] or "the default parameters"
    inputs = runs[-1]["inputs"] if inputs is None else inputs
    inputs = f"; {inputs}" if inputs else ""
    walls = [float(r["wall_time_s"]) for r in runs if r["wall_time_s"]]
    heaps = heaps_of(runs)
    wall = f"\n  wall per run {min(walls):.0f}-{max(walls):.0f} s" if walls else ""
    if walls and heaps:  # what a heap costs, the runs that gave none paid for (a step's or a setting's price)
        wall += (f"; {sum(walls) / 3600:.1f} h in all ({sum(walls) / 7200:.1f} h two at a time), "
                 f"{sum(walls) / len(heaps):.0f} s a heap")
    if len(heaps) < 2:
        angles = f"\n  heaps: {', '.join(f'{x:.2f}' for x in heaps) or 'none'} (n = {len(heaps)}: no interval)"
        return f"{head}\n  {what}{inputs}{angles}{wall}"
    v = _verdict(runs, target, tol)
    return (f"{head}\n  {what}{inputs}\n  heaps {', '.join(f'{x:.2f}' for x in heaps)}\n  {v.sentence()}; "
            f"{v.mean_angle_deg - target.angle_deg:+.2f} deg from the target\n  "
            f"{_cost(v.sd_angle_deg, len(heaps), len(runs), walls, half_width)}\n  {_rates(runs)}{wall}")


def _cost(sd: float, n_heaps: int, n_runs: int, walls: list[float], half_width: float) -> str:
    """The heaps a 95 % CI half-width of ``half_width`` takes at this scatter, the range of
    that figure over the sd's own 95 % CI, and the runs and hours at this probe's heap yield
    (runs that stood, partly stood or blew up give no heap but cost their time)."""
    need = seeds_for_half_width(sd, half_width)
    sd_ci = sd_ci95(sd, n_heaps)
    low, high = (seeds_for_half_width(x, half_width) for x in sd_ci)
    text = (f"a 95 % CI half-width of {half_width:g} deg at this sd (of {n_heaps} heaps) takes about {need} heaps "
            f"({low}-{high} over the sd's 95 % CI {sd_ci[0]:.2f} to {sd_ci[1]:.2f} deg)")
    runs = math.ceil(need * n_runs / n_heaps)
    text += f"; at this probe's yield of {n_heaps} heaps in {n_runs} runs about {runs} runs"
    if walls:
        median = statistics.median(walls)
        text += f", about {runs * median / 2 / 3600:.1f} h two at a time at the median {median:.0f} s a run"
    return text


def _rescue(r: dict) -> bool:
    """Whether the run blew up at the deck asked for and the runner ran it again at a smaller
    step (``rescue_timestep_rayleigh_fraction``, or the run's own step after its fill's)."""
    return str(r.get("reason") or "").startswith("rescued at")


def _blown(runs: list[dict]) -> int:
    """How many of the runs blew up at the deck asked for: recorded ``unstable``, or rescued
    by a rerun at a smaller step (the rerun's heap counts as the seed's)."""
    return sum(r["status"] == "unstable" or _rescue(r) for r in runs)


def _no_heap(runs: list[dict]) -> int:
    """How many of the finished columns gave no heap: they stood or partly stood."""
    return sum(r["status"] == "standing" or bool(r["partly_standing"]) for r in runs)


def _rates(runs: list[dict]) -> str:
    """How often a finished column gave no heap (it stood or partly stood) and a run blew up,
    with Clopper-Pearson 95 % CIs."""
    from scipy import stats

    def share(k: int, n: int) -> str:
        ci = stats.binomtest(k, n).proportion_ci(0.95)
        return f"{k} of {n} ({100 * ci.low:.0f}-{100 * ci.high:.0f} %)"
    no_heap = _no_heap(runs)
    blown = _blown(runs)
    rescued = sum(map(_rescue, runs))
    return (f"no heap (stood or partly stood): {share(no_heap, no_heap + len(heaps_of(runs)))} of the finished "
            f"columns; blown up: {share(blown, len(runs))} of the runs"
            + (f", {rescued} of them rescued by a rerun at a smaller step" if rescued else "")
            + " (Clopper-Pearson 95 % CIs)")


def _compared(heaps: list[float], ref: list[float], name: str, ref_name: str, half_width: float) -> str:
    """PROBE minus REFERENCE on the heaps' means, with the Welch 95 % CI, and how many heaps
    each probe needs for a 95 % CI half-width of ``half_width`` on that difference at their
    pooled sd (as many on both sides: the difference's sd is the pooled one times root 2)."""
    from scipy import stats

    if len(heaps) < 2 or len(ref) < 2:
        return f"{name} against {ref_name}: fewer than two heaps on a side, no interval"
    ci = stats.ttest_ind(heaps, ref, equal_var=False).confidence_interval(0.95)
    ratio = statistics.stdev(heaps) / statistics.stdev(ref)
    dfs = (len(heaps) - 1, len(ref) - 1)
    low, high = (ratio / math.sqrt(stats.f.ppf(q, *dfs)) for q in (0.975, 0.025))
    pooled = math.sqrt((dfs[0] * statistics.variance(heaps) + dfs[1] * statistics.variance(ref)) / sum(dfs))
    need = seeds_for_half_width(pooled * math.sqrt(2.0), half_width)
    return (f"{name} against {ref_name}: {statistics.fmean(heaps) - statistics.fmean(ref):+.2f} deg "
            f"(n = {len(heaps)} and {len(ref)}, Welch 95 % CI {ci.low:+.2f} to {ci.high:+.2f} deg); sd ratio "
            f"{ratio:.2f} (95 % CI {low:.2f}-{high:.2f}, F, normal heaps; the heaps a half-width takes go "
            f"with its square); a 95 % CI half-width of {half_width:g} deg on this difference takes about "
            f"{need} heaps a probe at their pooled sd of {pooled:.2f} deg")


def _known(names: list[str], probes: dict[str, list[dict]]) -> None:
    """Refuse a probe name the record does not hold, naming those it does."""
    if missing := [p for p in names if p not in probes]:
        raise InputError(f"no probe {missing[0]!r} in the record; known: {', '.join(probes)}")


def _pooled(name: str, probes: dict[str, list[dict]]) -> list[dict]:
    """The runs of the probes that ``name`` joins with ``+`` (a set of seeds run in two
    folders, say), which must share their parameters and inputs and repeat no seed."""
    parts = name.split("+")
    _known(parts, probes)
    first = probes[parts[0]][-1]
    for p in parts[1:]:
        last = probes[p][-1]
        for key in ("parameters", "inputs"):
            if last[key] != first[key]:
                raise InputError(f"{name}: {p} has other {key} than {parts[0]} ({last[key] or 'the defaults'} "
                                 f"against {first[key] or 'the defaults'}); pool only runs of one setting")
    runs = [r for p in parts for r in probes[p]]
    if repeated := sorted({str(s) for s, k in Counter(r["seed"] for r in runs).items() if k > 1}):
        raise InputError(f"{name}: seed {', '.join(repeated)} is in more than one of {', '.join(parts)}; "
                         f"pool probes of different seeds")
    return sorted(runs, key=_seed_key)


def _paired(runs: list[dict], ref: list[dict], name: str, ref_name: str) -> str:
    """PROBE minus REFERENCE seed by seed, over the seeds that give a heap in both, with the
    paired t 95 % CI (a seed fixes the insertion, so the part of the scatter it carries cancels)."""
    from scipy import stats

    ref_heaps = {r["seed"]: r["angle_deg"] for r in ref if is_heap(r)}
    pairs = [(r["seed"], r["angle_deg"], ref_heaps[r["seed"]]) for r in runs if is_heap(r) and r["seed"] in ref_heaps]
    seeds = ", ".join(str(s) for s, _, _ in pairs)
    if len(pairs) < 2:
        return (f"{name} against {ref_name} seed by seed: {len(pairs)} seed{'' if len(pairs) == 1 else 's'} "
                f"{'(' + seeds + ') ' if pairs else ''}a heap in both, no paired interval")
    diffs = [x - y for _, x, y in pairs]
    ci = stats.ttest_1samp(diffs, 0.0).confidence_interval(0.95)
    text = (f"{name} against {ref_name} seed by seed: {statistics.fmean(diffs):+.2f} +- {statistics.stdev(diffs):.2f} "
            f"deg over the {len(pairs)} seeds a heap in both ({seeds}), paired 95 % CI {ci.low:+.2f} to "
            f"{ci.high:+.2f} deg")
    if len(pairs) >= 3:  # how much of its heap a seed keeps from one probe to the other
        r = stats.pearsonr([x for _, x, _ in pairs], [y for _, _, y in pairs])
        text += f"; the seeds' two angles correlate by Pearson r = {r.statistic:+.2f} (p = {r.pvalue:.2f})"
    return text


def _fisher_p(k: int, n: int, k_ref: int, n_ref: int) -> float:
    """Fisher's exact two-sided p of k in n against k_ref in n_ref."""
    from scipy import stats

    return stats.fisher_exact([[k, n - k], [k_ref, n_ref - k_ref]]).pvalue


def _no_heaps(runs: list[dict], ref: list[dict], name: str, ref_name: str) -> str:
    """The two probes' shares of finished columns that gave no heap (stood or partly stood;
    a blown-up run is no finished column) and Fisher's exact test of their difference."""
    k, k_ref = _no_heap(runs), _no_heap(ref)
    n, n_ref = k + len(heaps_of(runs)), k_ref + len(heaps_of(ref))
    return (f"{name} against {ref_name}, no heap (stood or partly stood): {k} of {n} finished columns against "
            f"{k_ref} of {n_ref} (Fisher's exact p = {_fisher_p(k, n, k_ref, n_ref):.2f})")


def _blow_ups(runs: list[dict], ref: list[dict], name: str, ref_name: str) -> str:
    """The two probes' shares of blown-up runs and Fisher's exact test of their difference;
    over the seeds run in both, the seeds that blew up in one only and McNemar's exact test
    (a binomial test of those discordant seeds; fair only where the shared seeds were not
    picked by how either probe's runs ended)."""
    from scipy import stats

    k, n, k_ref, n_ref = _blown(runs), len(runs), _blown(ref), len(ref)
    text = (f"{name} against {ref_name}, blown up: {k} of {n} runs against {k_ref} of {n_ref} "
            f"(Fisher's exact p = {_fisher_p(k, n, k_ref, n_ref):.2f})")
    ref_blown = {r["seed"]: _blown([r]) for r in ref}
    shared = [(_blown([r]), ref_blown[r["seed"]]) for r in runs if r["seed"] in ref_blown]
    if shared:
        only, only_ref = sum(a > b for a, b in shared), sum(b > a for a, b in shared)
        text += (f"; over the {len(shared)} seeds run in both, {only} blew up in {name} only and {only_ref} in "
                 f"{ref_name} only")
        if only + only_ref:
            text += f" (McNemar's exact p = {stats.binomtest(only, only + only_ref).pvalue:.2f})"
    return text


def _walls(runs: list[dict], ref: list[dict], name: str, ref_name: str) -> str:
    """The two probes' wall per run over the seeds that ran without a blow-up in both: the
    medians and the median of the seeds' ratios with its range. Runs of other days shared
    the cores with other loads, so the step count (``fill_share.py``) is the firmer figure
    of a step's cost."""
    def walls(rs: list[dict]) -> dict:
        return {r["seed"]: float(r["wall_time_s"]) for r in rs if r["wall_time_s"] and not _blown([r])}

    mine, theirs = walls(runs), walls(ref)
    pairs = [(w, theirs[seed]) for seed, w in mine.items() if seed in theirs]
    if not pairs:
        return f"{name} against {ref_name}, wall: no seed ran without a blow-up in both"
    ratios = [x / y for x, y in pairs]
    return (f"{name} against {ref_name}, wall over the {len(pairs)} seeds that ran without a blow-up in both: median "
            f"{statistics.median(x for x, _ in pairs):.0f} s against {statistics.median(y for _, y in pairs):.0f} s "
            f"a run, the seeds' ratio {statistics.median(ratios):.2f} at the median "
            f"({min(ratios):.2f}-{max(ratios):.2f})")


def _rescued(names: list[str], probes: dict[str, list[dict]], target, tol: float, half_width: float) -> str:
    """The first probe's summary with each run that blew up replaced by the same seed's run in
    the first of the other probes (same parameters; another step, say) that did not blow up,
    at the cost of both attempts: what the fidelity option ``rescue_timestep_rayleigh_fraction``
    would have given it."""
    if len(names) < 2:
        raise InputError("give the probe and at least one probe of its reruns")
    _known(names, probes)
    base, *others = names
    params = probes[base][-1]["parameters"]
    for p in others:
        if (theirs := probes[p][-1]["parameters"]) != params:
            raise InputError(f"{p} has other parameters than {base} ({theirs or 'the defaults'} against "
                             f"{params or 'the defaults'}); a rerun of a seed must differ in its step or "
                             f"inputs only")
    merged, swapped, unmatched = [], [], []
    for r in probes[base]:
        if r["status"] == "unstable":
            rerun = next((x for p in others for x in probes[p] if x["seed"] == r["seed"] and x["status"] != "unstable"),
                         None)
            if rerun is not None:  # its cost is both attempts' (a rescued run's wall has both)
                both = (rerun,) if _rescue(rerun) else (r, rerun)
                walls = [float(x["wall_time_s"]) for x in both if x["wall_time_s"]]
                merged.append({**rerun, "wall_time_s": sum(walls) if walls else rerun["wall_time_s"]})
                swapped.append(rerun)
                continue
            unmatched.append(str(r["seed"]))
        merged.append(r)
    inputs = " | ".join(f"{p}: {probes[p][-1]['inputs'] or 'the embedded inputs'}" for p in names)
    text = _summary(f"{base} with its blow-ups rerun", merged, target, tol, half_width, inputs=inputs)
    lines = text.split("\n")
    by = {p: [str(x["seed"]) for x in swapped if x["probe"] == p] for p in others}
    note = f"  reruns in place of blow-ups: {len(swapped)}" + "".join(
        f"; seeds {', '.join(seeds)} from {p}" for p, seeds in by.items() if seeds)
    if unmatched:
        note += f"; blow-ups without a rerun: {len(unmatched)} (seeds {', '.join(unmatched)})"
    return "\n".join([lines[0], note, *lines[1:]])


def _values(runs: list[dict]) -> dict[str, float]:
    """A probe's factors off the embedded defaults, from its last run's ``parameters``."""
    return {k: float(v) for k, v in (kv.split("=") for kv in runs[-1]["parameters"].split())}


def _trend(factor: str, names: list[str], probes: dict[str, list[dict]], embedded) -> dict:
    """The heaps of ``names`` against ``factor`` (every other factor and input alike), an OLS
    line and the factor's values whose 95 % confidence band of the line holds the target."""
    from strawcal.space import ParameterSpace

    code = ParameterSpace.code_of_key().get(factor)
    if code is None:
        raise InputError(f"{factor!r} is not a factor; name one by its name or code, e.g. G or jkr_surface_energy")
    name = ParameterSpace.known_name(code)
    if len(names) < 2 or len(set(names)) < len(names):
        raise InputError(f"give two or more different probes after {factor} (got {len(names)}: {' '.join(names)})")
    if missing := [n for n in names if n not in probes]:
        raise InputError(f"no probe {missing[0]!r} in the record; known: {', '.join(probes)}")
    default = embedded.space.factor(name).default
    levels, others = {}, {}
    for n in names:
        values = _values(probes[n])
        levels[n] = values.pop(name, default)
        others[n] = (values, probes[n][-1]["inputs"])
    first = names[0]
    if odd := next((n for n in names[1:] if others[n] != others[first]), None):
        (va, ia), (vb, ib) = others[odd], others[first]
        what = [f"{k} {va.get(k, 'default')} against {vb.get(k, 'default')}" for k in sorted(set(va) | set(vb))
                if va.get(k) != vb.get(k)] + ([f"inputs '{ia or 'embedded'}' against '{ib or 'embedded'}'"]
                                              if ia != ib else [])
        raise InputError(f"{odd!r} and {first!r} differ in more than {name}: {'; '.join(what)}; "
                         f"give probes that differ in {name} only")
    if len(set(levels.values())) < 2:
        raise InputError(f"the probes share one value of {name} ({levels[first]:g}); a line needs two or more")
    x = [levels[n] for n in names for _ in heaps_of(probes[n])]
    y = [h for n in names for h in heaps_of(probes[n])]
    if len(y) < 3:
        raise InputError(f"{len(y)} heaps in all; a line with an interval needs three or more")
    return {"name": name, "code": code, "unit": embedded.space.factor(name).unit, "probes": names,
            "heaps": {n: heaps_of(probes[n]) for n in names}, "levels": levels, "x": x, "y": y,
            "lumps": {n: [r["angle_deg"] for r in probes[n] if r["partly_standing"]] for n in names},
            "failed": {n: Counter(r["status"] for r in probes[n] if r["status"] != "ok") for n in names},
            "runs": [r for n in names for r in probes[n]]}


def _band(trend: dict, grid):
    """(fitted OLS results, mean line and its 95 % confidence band on ``grid``)."""
    import numpy as np
    import statsmodels.api as sm

    fit = sm.OLS(np.asarray(trend["y"]), sm.add_constant(np.asarray(trend["x"]))).fit()
    band = fit.get_prediction(sm.add_constant(np.asarray(grid), has_constant="add")).summary_frame(alpha=0.05)
    return fit, band["mean"].to_numpy(), band["mean_ci_lower"].to_numpy(), band["mean_ci_upper"].to_numpy()


def _trend_text(trend: dict, target: float) -> str:
    import numpy as np

    x = np.asarray(trend["x"])
    grid = np.linspace(x.min(), x.max(), 2001)
    fit, mean, low, high = _band(trend, grid)
    (b0, b1), (c1l, c1h) = fit.params, fit.conf_int(0.05)[1]
    lines = [f"trend of the heaps in {trend['name']} ({trend['code']}), n = {len(x)} heaps:"]
    for n in trend["probes"]:
        extra = ", ".join([f"{len(trend['lumps'][n])} partly standing left out"] * bool(trend["lumps"][n])
                          + [f"{k} {s}" for s, k in sorted(trend["failed"][n].items())])
        heaps = trend["heaps"][n]
        spread = f" +- {statistics.stdev(heaps):.2f}" if len(heaps) > 1 else ""  # the band assumes one sd
        at_level = f"{statistics.fmean(heaps):.2f}{spread} deg" if heaps else "no angle"
        lines.append(f"  {trend['levels'][n]:g}: {at_level} over {len(heaps)} heaps ({n}"
                     + (f"; {extra})" if extra else ")"))
    lines.append(f"  line: {b0:.2f} {b1:+.2f} x deg (slope 95 % CI {c1l:+.2f} to {c1h:+.2f} deg per "
                 f"{trend['unit'] or 'unit'}; "
                 f"residual sd {np.sqrt(fit.scale):.2f} deg, R2 {fit.rsquared:.2f})")
    lines.append(f"  pooled over the {len(trend['probes'])} probes' {len(trend['runs'])} runs: {_rates(trend['runs'])}")
    at_levels = sorted(set(trend["levels"].values()))
    _, m_at, lo_at, hi_at = _band(trend, at_levels)
    lines.append("  the line and its 95 % band at the probes' levels: " + "; ".join(
        f"{v:g}: {m:.2f} deg ({lo:.2f}-{hi:.2f})" for v, m, lo, hi in zip(at_levels, m_at, lo_at, hi_at, strict=True)))
    fit_at = grid[np.argmin(np.abs(mean - target))] if mean.min() <= target <= mean.max() else None
    inside = grid[(low <= target) & (target <= high)]
    if inside.size == 0:
        side = "above" if target > high.max() else "below"
        lines.append(f"  the target {target:g} deg lies {side} the line's 95 % band over the whole span "
                     f"{grid[0]:g}-{grid[-1]:g}: no value there calibrates")
        return "\n".join(lines)
    lo_open, hi_open = inside[0] == grid[0], inside[-1] == grid[-1]
    at = f"the line meets it at {fit_at:.4g}" if fit_at is not None else "the line does not meet it within the span"
    lines.append(f"  the target {target:g} deg: {at}; the 95 % band holds it for {trend['code']} in "
                 f"{'<= ' if lo_open else ''}{inside[0]:.4g} to {inside[-1]:.4g}{' or more' if hi_open else ''}"
                 + (" (open: the band still holds the target at the probes' edge)" if lo_open or hi_open else ""))
    return "\n".join(lines)


def _trend_plot(trend: dict, target: float, tol: float, fidelity: str, out: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    x = np.asarray(trend["x"])
    grid = np.linspace(x.min(), x.max(), 201)
    _, mean, low, high = _band(trend, grid)
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    ax.axhspan(target - tol, target + tol, color="tab:green", alpha=0.35, lw=0, label=f"target ± {tol:.2f}°")
    ax.axhline(target, color="tab:green", lw=1)
    ax.fill_between(grid, low, high, color="tab:blue", alpha=0.18, lw=0, label="line's 95 % confidence band")
    ax.plot(grid, mean, color="tab:blue", lw=1.5, label="OLS line of the heaps")
    ax.plot(x, trend["y"], "o", ms=4, color="0.4", label="a heap")
    lumps = [(trend["levels"][n], a) for n in trend["probes"] for a in trend["lumps"][n]]
    if lumps:
        ax.plot(*zip(*lumps, strict=True), "x", ms=7, color="tab:red", label="partly standing (left out)")
    ax.set_xlabel(f"{trend['name']} ({trend['code']}, {trend['unit'] or '-'})")
    ax.set_ylabel("image angle of repose (deg)")
    ax.set_title(f"Heaps at {fidelity} against {trend['code']}: {len(x)} heaps, {len(trend['probes'])} probes",
                 fontsize=10)
    ax.legend(fontsize=7, frameon=False)
    fig.tight_layout()
    _save(fig, out)
    plt.close(fig)


def _plot(probes: dict[str, list[dict]], target: float, tol: float, target_ci, fidelity: str, out: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(probes)
    seen = [r["angle_deg"] for runs in probes.values() for r in runs if r["angle_deg"] is not None] + [target]
    lo, hi = min(seen) - 4.0, max(seen) + 4.0  # a two-heap interval would squash the rest
    fig, ax = plt.subplots(figsize=(10.5, 0.5 * len(names) + 1.6))
    if target_ci:
        ax.axvspan(*target_ci, color="tab:green", alpha=0.12, lw=0, label="target's 95 % CI")
    ax.axvspan(target - tol, target + tol, color="tab:green", alpha=0.35, lw=0, label=f"target ± {tol:.2f}°")
    ax.axvline(target, color="tab:green", lw=1)
    for y, name in enumerate(names):
        runs = probes[name]
        heaps = heaps_of(runs)
        ax.plot(heaps, [y] * len(heaps), "o", ms=4, color="0.55", alpha=0.7, zorder=2)
        lumps = [r["angle_deg"] for r in runs if r["partly_standing"]]
        ax.plot(lumps, [y] * len(lumps), "x", ms=6, color="tab:red", zorder=2)
        off = ""
        if len(heaps) >= 2:  # the verdict's own 95 % CI of the mean, as the summary prints it
            v = _verdict(runs, target, tol)
            (low, high), m = v.ci95_deg, v.mean_angle_deg
            ax.errorbar(m, y, xerr=[[m - low], [high - m]], fmt="s", color="k", ms=6, capsize=4, zorder=3)
            off = f"; CI {low:.0f} to {high:.0f}°" if low < lo or high > hi else ""
        others = Counter(r["status"] for r in runs if r["status"] != "ok")
        ax.annotate(f"n = {len(heaps)}" + (f", +{len(lumps)} partly standing" if lumps else "")
                    + "".join(f", +{k} {status}" for status, k in sorted(others.items())) + off,
                    (1.01, y), xycoords=("axes fraction", "data"), va="center", fontsize=8)
    ax.plot([], [], "o", color="0.55", label="a heap")
    ax.plot([], [], "x", color="tab:red", label="partly standing (left out)")
    ax.errorbar([], [], xerr=[], fmt="s", color="k", capsize=4, label="mean of the heaps, 95 % CI")
    ax.set_xlim(lo, hi)
    ax.set_yticks(range(len(names)), names, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("image angle of repose (deg)")
    ax.set_title(f"Probes at {fidelity} against the target", fontsize=10)
    ax.legend(fontsize=7, loc="lower left", bbox_to_anchor=(0, 1.06), ncol=3, frameon=False)
    fig.tight_layout()
    _save(fig, out, bbox_inches="tight")
    plt.close(fig)


if __name__ == "__main__":
    main()
