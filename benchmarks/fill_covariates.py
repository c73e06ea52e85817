"""Does anything known before the cylinder lifts predict a heap's angle? If it did, an
adjustment on it (a control variate) would cut the heaps a standard verification takes.

The heap angle scatters by 4-7 deg from seed to seed at standard, and a 95 % CI half-width of
2 deg takes 22-48 heaps there (``probe_record.py``). The fill differs from seed to seed too:
how many spheres the strike-off leaves, the straw mass in the cylinder, its fill height and
bulk density, the top of the settled column. Where one of them correlates with the angle
within a probe, regressing the angle on it removes the share r^2 of the scatter's variance
(and of the heaps needed), and the lab's own fill would say where to evaluate it.

The heaps are the probe record's (``benchmarks/records/standard_probes.csv``: finished ok,
with an image angle, not partly standing, exactly as ``probe_record.py`` counts them); each
heap's fill is read from its run folder (``RUNS/PROBE/RUN/result.json``), and heaps whose
folder is gone are counted and left out. Each covariate and angle is centred on its probe's
mean (probes with at least ``--min-heaps`` heaps), so what is compared is seed-to-seed
scatter, not the probes' settings. Printed: per covariate the within-probe correlation r
with its Fisher 95 % CI (the probe means cost their degrees of freedom) and the largest
share of variance an adjustment could remove at the CI's edge; then all covariates at once
(statsmodels OLS with a probe term against the probe term alone: partial R^2 and the F test).
Usage:

    python benchmarks/fill_covariates.py [--record benchmarks/records/standard_probes.csv]
        [--runs runs] [--min-heaps 3]
"""

import argparse
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import statsmodels.formula.api as smf
from probe_record import RECORD, is_heap, read_record
from scipy import stats
from statsmodels.stats.anova import anova_lm

from strawcal.errors import InputError

# what the run knows once the column is filled and struck off, before the cylinder moves
COVARIATES = {
    "spheres": ("spheres after the strike-off", lambda r: r["n_particles"]),
    "mass": ("straw mass in the cylinder (kg)", lambda r: r["bulk"]["straw_mass_kg"]),
    "fill": ("fill height (m)", lambda r: r["bulk"]["fill_height_m"]),
    "density": ("bulk density (kg/m3)", lambda r: r["bulk"]["bulk_density_kg_m3"]),
    "settled_top": ("top of the settled column (m)", lambda r: r["phases"]["settled"]["top"]),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--record", type=Path, default=RECORD, help=f"the probe record (default: {RECORD})")
    ap.add_argument("--runs", type=Path, default=Path("runs"), help="where the probes' folders are (default: runs)")
    ap.add_argument("--min-heaps", type=int, default=3, help="the fewest heaps a probe needs to count (default: 3)")
    a = ap.parse_args()
    if a.min_heaps < 2:
        ap.error(f"--min-heaps {a.min_heaps}: a probe's scatter needs at least 2 heaps")
    try:
        table, missing = heap_fills(read_record(a.record), a.runs)
        print(report(table, missing, a.min_heaps))
    except InputError as exc:
        ap.error(str(exc))


def heap_fills(rows: list[dict], runs: Path) -> tuple[pd.DataFrame, int]:
    """One row per recorded heap whose run folder is here: probe, angle and the covariates;
    and how many heaps had no folder (or a result.json without its fill)."""
    out, missing = [], 0
    for r in filter(is_heap, rows):
        path = runs / r["probe"] / r["run"] / "result.json"
        try:
            result = json.loads(path.read_text())
            fills = {k: float(get(result)) for k, (_, get) in COVARIATES.items()}
        except (OSError, ValueError, KeyError, TypeError):
            missing += 1
            continue
        out.append({"probe": r["probe"], "angle": r["angle_deg"], **fills})
    return pd.DataFrame(out, columns=["probe", "angle", *COVARIATES]), missing


def report(table: pd.DataFrame, missing: int, min_heaps: int) -> str:
    counts = table.groupby("probe")["angle"].transform("count") if len(table) else table["angle"]
    t = table[counts >= min_heaps]
    n, k = len(t), t["probe"].nunique()
    head = (f"fill covariates of the heap angle within probes: {n} heaps of {k} probes with >= {min_heaps} heaps"
            f" ({missing} recorded heaps without their run folder or its fill left out)")
    if n - k < len(COVARIATES) + 2:  # the fit of all covariates at once keeps at least one degree of freedom
        raise InputError(f"{n} heaps in {k} probes leave {n - k} degrees of freedom beyond the probes' means, "
                         f"fewer than the {len(COVARIATES) + 2} the {len(COVARIATES)} covariates need: record more "
                         "runs with probe_record.py or lower --min-heaps")
    centred = t[["angle", *COVARIATES]] - t.groupby("probe")[["angle", *COVARIATES]].transform("mean")
    lines = [head, f"  the angle's within-probe sd: {math.sqrt((centred['angle'] ** 2).sum() / (n - k)):.2f} deg"]
    for key, (label, _) in COVARIATES.items():
        x = centred[key]
        if float((x ** 2).sum()) == 0.0:
            lines.append(f"  {label:32s} the same in every heap of a probe: no correlation")
            continue
        r = float(np.clip(np.corrcoef(x, centred["angle"])[0, 1], -0.999999, 0.999999))  # atanh is finite
        # a partial correlation given the k probe means: Fisher's z with n - (k - 1) - 3 degrees
        se = 1.0 / math.sqrt(max(n - k - 2, 1))
        low, high = (math.tanh(math.atanh(r) + s * stats.norm.ppf(0.975) * se) for s in (-1, 1))
        lines.append(f"  {label:32s} r = {r:+.2f} (95 % CI {low:+.2f} to {high:+.2f}); an adjustment on it "
                     f"removes at most {100 * max(low ** 2, high ** 2):.0f} % of the variance")
    full = smf.ols("angle ~ C(probe) + " + " + ".join(COVARIATES), data=t).fit()
    base = smf.ols("angle ~ C(probe)", data=t).fit()
    test = anova_lm(base, full)
    partial = 1.0 - full.ssr / base.ssr
    # adjusted for the covariates' own degrees of freedom: noise alone gives about q / (n - k)
    adjusted = 1.0 - (full.ssr / full.df_resid) / (base.ssr / base.df_resid)
    lines.append(f"  all {len(COVARIATES)} at once (OLS with a probe term, against the probe term alone): partial R2 "
                 f"{partial:.2f} (adjusted {adjusted:.2f}), F test p = {test['Pr(>F)'].iloc[1]:.2f}; an adjustment on "
                 f"them would cut the heaps a given half-width takes by about {100 * max(adjusted, 0.0):.0f} %")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
