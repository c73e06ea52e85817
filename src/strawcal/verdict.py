"""Verification as an equivalence test, and the target's own uncertainty.

A calibration is ``verified`` when the 90 % confidence interval of (simulated mean -
target) lies inside +-tolerance: two one-sided tests at 5 % (TOST, Schuirmann 1987). It is
``consistent`` when it is not verified but the 95 % interval contains 0 (the data cannot
tell it from the target), and ``rejected`` otherwise. When the target is itself a mean of
n_t physical tests with sd s_t, the difference's standard error is sqrt(s^2/n + s_t^2/n_t)
with Welch-Satterthwaite degrees of freedom: a calibration cannot be more exact than its
target.

A search (BO, mfbo) verifies one candidate after another and stops at the first verified
set, so a 5 % test per set would let k sets claim a false ``verified`` with a chance of up
to k x 5 %. Its j-th set is therefore tested at 5 %/(j (j + 1)) (``sequential_alpha``: 2.5,
0.83, 0.42, 0.25 % ...), levels that sum to 5 % (1 - 1/(k + 1)) over k sets, under 5 % however
many it makes (alpha spending by Bonferroni's inequality), so that whichever set the search
stands by, a ``verified`` is wrong at most 5 % of the time. Every set with a heap counts, one
cut short as clearly off too: a rule that skipped sets by their own data would not keep the
bound (a BO set of no heap at all, which no test could verify, leaves its level to the next). A lone verification (``strawcal verify``) stays at 5 %. ``consistent`` and
``rejected`` keep the 95 % interval of each set: ``consistent`` claims only that the data
cannot tell the set from the target, and a summary that stands by one of several sets says
how many it made (``attempts_text``).

A column that stood (no heap, so no angle) is counted, not dropped unremarked: every
repetition of the physical test gave a heap, so a set that leaves columns standing does not
reproduce it, and the mean of the columns that did collapse lacks the steepest outcomes.
With any standing column a set is at most ``consistent``; it is ``rejected`` when at least
half the finished columns stood (the typical test at that set is then no heap at all).

A column that partly stood (two or more silhouette flanks steeper than 70 degrees,
``strawcal.geometric.wall_flanks``: a cohesive lump with a wall beside a slope) has an image
angle, but that angle averages a wall and a slope, and no repetition of the physical test
showed one. It is treated as a standing column: listed with its angle, left out of the mean,
and counted in the cap above. Measured at standard (docs/standard_probes.md, ``make standard``
from Table 5's corner): one such lump of 55.27 deg turned eight heaps of 35.25 deg (95 % CI
32.23-38.28, rejected) into a "consistent" 37.48 deg (CI 31.73-43.23).

>>> v = equivalence_verdict([42.1, 42.5, 42.2, 42.4, 42.3], 42.3, 0.5)
>>> v.verdict, v.n_ok
('verified', 5)
>>> equivalence_verdict([38.0, 45.0, 41.0], 42.3, 0.5).verdict
'consistent'
>>> equivalence_verdict([30.0, 31.0, 30.5], 42.3, 0.5).verdict
'rejected'
>>> equivalence_verdict([42.1, 42.5, 42.2, 42.4, 42.3], 42.3, 0.5, n_standing=1).verdict
'consistent'
>>> equivalence_verdict([42.1, 42.5, 42.2, 42.4, 42.3], 42.3, 0.5, partly_standing_deg=[55.3]).verdict
'consistent'
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace

import numpy as np
from scipy import stats

from .errors import AnalysisError, OptionError
from .geometric import wall_flanks

VERDICTS = ("verified", "consistent", "rejected")
RULE = ("verified: the 90 % CI of the mean minus the target lies inside +-tolerance (two "
        "one-sided tests at 5 %; a search's j-th set at 5 %/(j(j+1)), with the matching CI); "
        "consistent: not verified, but the 95 % CI contains the target; "
        "rejected: otherwise; with a standing column (no heap) or a partly standing one (2 or more "
        "flanks above 70 deg, not in the mean) at most consistent, rejected when at least half "
        "the columns stood wholly or partly")
PARTLY_STANDING_FLANKS = 2  # flanks steeper than geometric.STANDING_WALL_DEG that mark a lump
POWER = 0.8  # the power at which verification sets are sized (true difference 0)
ALPHA = 0.05  # the level of each one-sided test of a lone verification


def sequential_alpha(j: int) -> float:
    """The TOST level of a search's ``j``-th verification set (1, 2, ...): ``ALPHA / (j (j + 1))``,
    whose sum over k sets is ``ALPHA (1 - 1/(k + 1))``: under ``ALPHA`` however many sets a
    search makes (the module doc). It falls more slowly than halving (0.12 % against 0.08 % at
    the sixth set), as a search that stops sets early as clearly off makes several.

    >>> [round(sequential_alpha(j), 5) for j in (1, 2, 3)], sum(sequential_alpha(j) for j in range(1, 200)) < ALPHA
    ([0.025, 0.00833, 0.00417], True)
    """
    if j < 1:
        raise ValueError(f"set number {j!r}: the first set of a search is 1")
    return ALPHA / (j * (j + 1))


@dataclass(frozen=True)
class Target:
    """The measured angle of repose: a mean over ``n`` physical tests with sd ``sd_deg``
    (``n = 0``: a value taken as exact)."""

    angle_deg: float
    sd_deg: float = 0.0
    n: int = 0

    @property
    def exact(self) -> bool:
        return self.n < 2 or self.sd_deg <= 0

    def ci95_deg(self) -> list[float] | None:
        if self.exact:
            return None
        half = ci95_half_width(self.sd_deg, self.n)
        return [self.angle_deg - half, self.angle_deg + half]


def ci95_half_width(sd_deg: float, n: int) -> float:
    """The half-width of the 95 % t interval of a mean of ``n`` values of sd ``sd_deg``
    (infinite below two values).

    >>> round(ci95_half_width(4.0, 10), 2), ci95_half_width(4.0, 1)
    (2.86, inf)
    """
    if n < 2:
        return math.inf
    return float(stats.t.ppf(0.975, n - 1) * sd_deg / math.sqrt(n))


def sd_ci95(sd_deg: float, n: int) -> tuple[float, float]:
    """The 95 % chi-square interval of a normal scatter's sd estimated as ``sd_deg`` from ``n``
    values: how far a planning figure from a few seeds may be off (infinite below two values).

    >>> [round(x, 2) for x in sd_ci95(6.84, 9)]
    [4.62, 13.1]
    """
    if n < 2:
        return 0.0, math.inf
    df = n - 1
    return (float(sd_deg * math.sqrt(df / stats.chi2.ppf(0.975, df))),
            float(sd_deg * math.sqrt(df / stats.chi2.ppf(0.025, df))))


def _within(value: object, low: float, high: float, *, low_open: bool = False) -> bool:
    """Whether ``value`` is a real number (not a bool) in [low, high], or (low, high]."""
    return (not isinstance(value, bool) and isinstance(value, int | float) and math.isfinite(value)
            and (low < value if low_open else low <= value) and value <= high)


def resolve_target(default: float, given: float | None) -> float:
    """``given`` (a --target) or the config's ``default``; an error unless it is an angle of
    repose in [1, 89] degrees, the rule of ``campaign.target_angle_deg``.

    >>> resolve_target(42.3, None), resolve_target(42.3, 40)
    (42.3, 40.0)
    """
    t = default if given is None else given
    if not _within(t, 1, 89):
        raise OptionError(f"--target {t!r} must be an angle of repose in degrees, from 1 to 89 "
                          "(e.g. 42.3)")
    return float(t)


def require_positive(flag: str, value: float, example: str) -> float:
    """``value`` of an option that must be a positive finite number, else an error naming it.

    >>> require_positive("--ci-half-width", 2, "2")
    2.0
    """
    if not _within(value, 0, math.inf, low_open=True):
        raise OptionError(f"{flag} {value!r} must be a positive number, e.g. {example}")
    return float(value)


def require_tolerance_percent(value: float) -> float:
    """A ``--tolerance-percent``: the rule of ``campaign.tolerance_percent``, (0, 50] % of the
    target, for every command that takes one.

    >>> require_tolerance_percent(1)
    1.0
    """
    if not _within(value, 0, 50, low_open=True):
        raise OptionError(f"--tolerance-percent {value!r} must lie in (0, 50] % of the target, e.g. 1")
    return float(value)


def target_from_angles(angles: Sequence[float]) -> dict:
    """The target from repetitions of the physical test: mean, sd, n and the 95 % CI.

    >>> t = target_from_angles([41.0, 42.0, 43.0, 44.0])
    >>> t["mean_deg"], t["n"], [round(x, 2) for x in t["ci95_deg"]]
    (42.5, 4, [40.45, 44.55])
    """
    a = np.asarray(angles, float)
    if a.size < 2:
        raise AnalysisError("a target with its own uncertainty needs at least two photos (repetitions)")
    sd = float(a.std(ddof=1))
    half = ci95_half_width(sd, a.size)
    m = float(a.mean())
    return {"mean_deg": m, "sd_deg": sd, "n": int(a.size), "ci95_deg": [m - half, m + half],
            "angles_deg": a.tolist()}


@dataclass(frozen=True)
class Verdict:
    verdict: str
    mean_angle_deg: float | None
    sd_angle_deg: float | None
    n_ok: int
    ci95_deg: list[float] | None        # of the simulated mean
    tost_difference_deg: list[float] | None   # of mean - target: the 1 - 2 tost_alpha CI (TOST)
    ci95_difference_deg: list[float] | None
    target_angle_deg: float
    target_ci95_deg: list[float] | None
    tolerance_deg: float
    n_standing: int = 0     # columns that stood: no angle, not in the mean (module doc)
    rule: str = RULE
    # angles of the columns that partly stood (a wall beside a slope): not in the mean
    partly_standing_deg: list[float] = field(default_factory=list)
    tost_alpha: float = ALPHA  # each one-sided test's level (sequential_alpha in a search)

    @property
    def n_partly_standing(self) -> int:
        return len(self.partly_standing_deg)

    @property
    def n_finished(self) -> int:
        """Every column the set judged: heaps, partly and wholly standing ones."""
        return self.n_ok + self.n_standing + self.n_partly_standing

    def to_json(self) -> dict:
        return {**asdict(self), "n_partly_standing": self.n_partly_standing}

    @classmethod
    def from_json(cls, data: Mapping) -> Verdict:
        """The verdict a summary stored (``to_json``; older summaries lack the newer fields and
        name the TOST interval ``ci90_difference_deg``, at 5 %)."""
        data = {("tost_difference_deg" if k == "ci90_difference_deg" else k): v for k, v in data.items()}
        return cls(**{k: v for k, v in data.items() if k != "n_partly_standing"})

    def sentence(self) -> str:
        """One line that leads with the verdict."""
        if self.mean_angle_deg is None:
            stood = "; ".join(x for x in (f"{self.n_standing} columns stood" if self.n_standing else "",
                                          self._partly_text()) if x)
            return f"{self.verdict.upper()}: no verification run gave a heap" + (f" ({stood})" if stood else "")
        if self.n_ok == 1:  # one heap has no spread to show: its sd is stored as 0, not measured
            angle = f"{self.mean_angle_deg:.2f} deg from 1 seed, no interval from one seed"
        else:
            angle = (f"{self.mean_angle_deg:.2f} +- {self.sd_angle_deg:.2f} deg over {self.n_ok} seeds, "
                     f"95 % CI {self.ci95_deg[0]:.2f}-{self.ci95_deg[1]:.2f} deg")
        tgt = (f"target {self.target_angle_deg:g} deg (95 % CI {self.target_ci95_deg[0]:.2f}-"
               f"{self.target_ci95_deg[1]:.2f})" if self.target_ci95_deg else f"target {self.target_angle_deg:g} deg")
        stood = (f"; {self.n_standing} of {self.n_finished} columns stood (no heap, not in "
                 "the mean)" if self.n_standing else "")
        partly = f"; {self._partly_text()}" if self.partly_standing_deg else ""
        level = ""
        if not math.isclose(self.tost_alpha, ALPHA):
            j = round((math.sqrt(1 + 4 * ALPHA / self.tost_alpha) - 1) / 2)  # ALPHA / (j (j + 1))
            level = f"; equivalence tested at {100 * self.tost_alpha:.3g} %" + (
                f" (set {j} of a search, 5 %/({j} x {j + 1}))"
                if j >= 1 and math.isclose(sequential_alpha(j), self.tost_alpha) else "")
        return (f"{self.verdict.upper()}: {angle}; {tgt}, tolerance +-{self.tolerance_deg:.3g} deg"
                f"{stood}{partly}{level}")

    def _partly_text(self) -> str:
        if not self.partly_standing_deg:
            return ""
        return (f"{self.n_partly_standing} of {self.n_finished} columns partly stood (a wall beside a "
                f"slope, not in the mean: {', '.join(f'{a:.2f}' for a in self.partly_standing_deg)} deg)")


def _se_df(sd: float, n: int, target: Target) -> tuple[float, float]:
    v1 = sd**2 / n
    if target.exact:
        return math.sqrt(v1), n - 1
    v2 = target.sd_deg**2 / target.n
    if v1 + v2 == 0:
        return 0.0, n - 1
    df = (v1 + v2) ** 2 / (v1**2 / (n - 1) + v2**2 / (target.n - 1)) if v1 > 0 else target.n - 1
    return math.sqrt(v1 + v2), df


def partly_standing(run: Mapping) -> bool:
    """True for a finished run with an angle whose silhouettes show a wall: at least
    ``PARTLY_STANDING_FLANKS`` flanks steeper than 70 degrees (the module doc).

    >>> partly_standing({"status": "ok", "angle_deg": 55.3, "image": {"views": [
    ...     {"left_deg": 20.1, "right_deg": 84.0}, {"left_deg": 77.5, "right_deg": 31.0}]}})
    True
    """
    return (run.get("status") == "ok" and run.get("angle_deg") is not None
            and wall_flanks(run.get("image"))[0] >= PARTLY_STANDING_FLANKS)


def lump_note(angle_deg: float) -> str:
    """How a fit, a step or a responses file names a partly standing run it leaves out.

    >>> lump_note(55.317)
    'partly standing (55.32 deg averages a wall and a slope; not a heap, left out)'
    """
    return f"partly standing ({angle_deg:.2f} deg averages a wall and a slope; not a heap, left out)"


def heap_angles(runs: Sequence[Mapping]) -> list[float]:
    """The angles of the runs that collapsed into a heap: ``ok``, with an angle, not partly
    standing. The angles a verification's mean and interval are made of."""
    return [r["angle_deg"] for r in runs
            if r["status"] == "ok" and r.get("angle_deg") is not None and not partly_standing(r)]


def verdict_of_runs(runs: Sequence[Mapping], target: float | Target, tolerance_deg: float,
                    alpha: float = ALPHA) -> Verdict:
    """The verdict of a verification set of finished runs (each with ``status`` and
    ``angle_deg``, and ``image`` where views were measured): the angles of the heaps, with the
    ``standing`` and the partly standing columns counted.

    >>> runs = [{"status": "ok", "angle_deg": a} for a in (42.1, 42.5, 42.2)]
    >>> v = verdict_of_runs(runs + [{"status": "standing", "angle_deg": None}] * 3, 42.3, 0.5)
    >>> v.verdict, v.n_ok, v.n_standing
    ('rejected', 3, 3)
    """
    partly = [r["angle_deg"] for r in runs if partly_standing(r)]
    n_standing = sum(r["status"] == "standing" for r in runs)
    return equivalence_verdict(heap_angles(runs), target, tolerance_deg, n_standing=n_standing,
                               partly_standing_deg=partly, alpha=alpha)


def equivalence_verdict(angles: Sequence[float], target: float | Target, tolerance_deg: float, *,
                        n_standing: int = 0, partly_standing_deg: Sequence[float] = (),
                        alpha: float = ALPHA) -> Verdict:
    """The verdict of a verification set of simulated heap ``angles``, with ``n_standing``
    more columns that stood and the angles of those that partly stood, its equivalence tested
    at ``alpha`` (``sequential_alpha`` for a search's sets; see the module doc).

    >>> equivalence_verdict([42.2, 42.4, 42.3, 42.35], 42.3, 0.2).verdict
    'verified'
    >>> equivalence_verdict([42.2, 42.4, 42.3, 42.35], 42.3, 0.2, alpha=sequential_alpha(3)).verdict
    'consistent'
    """
    t = target if isinstance(target, Target) else Target(float(target))
    if not (math.isfinite(tolerance_deg) and tolerance_deg > 0):
        raise AnalysisError(f"tolerance {tolerance_deg!r} deg must be a positive number")
    if not 0 < alpha <= ALPHA:
        raise AnalysisError(f"equivalence level {alpha!r} must lie in (0, {ALPHA}]")
    v = _angle_verdict(angles, t, tolerance_deg, alpha)
    partly = [float(a) for a in partly_standing_deg]
    not_heaps = int(n_standing) + len(partly)
    if not not_heaps:
        return v
    verdict = "rejected" if not_heaps >= v.n_ok or v.verdict == "rejected" else "consistent"
    return replace(v, verdict=verdict, n_standing=int(n_standing), partly_standing_deg=partly)


def _angle_verdict(angles: Sequence[float], t: Target, tolerance_deg: float, alpha: float) -> Verdict:
    a = np.asarray([x for x in angles if x is not None and math.isfinite(x)], float)
    n = int(a.size)
    if n == 0:
        return Verdict("rejected", None, None, 0, None, None, None, t.angle_deg, t.ci95_deg(), tolerance_deg,
                       tost_alpha=alpha)
    mean = float(a.mean())
    if n == 1:  # no spread: nothing can be shown either way
        return Verdict("consistent" if abs(mean - t.angle_deg) <= tolerance_deg else "rejected", mean,
                       0.0, 1, None, None, None, t.angle_deg, t.ci95_deg(), tolerance_deg, tost_alpha=alpha)
    sd = float(a.std(ddof=1))
    d = mean - t.angle_deg
    se, df = _se_df(sd, n, t)
    h_tost, h95 = stats.t.ppf(1 - alpha, df) * se, stats.t.ppf(0.975, df) * se
    own = ci95_half_width(sd, n)
    tost, ci95 = [d - h_tost, d + h_tost], [d - h95, d + h95]
    if -tolerance_deg < tost[0] and tost[1] < tolerance_deg:
        verdict = "verified"
    elif ci95[0] <= 0 <= ci95[1]:
        verdict = "consistent"
    else:
        verdict = "rejected"
    return Verdict(verdict, mean, sd, n, [mean - own, mean + own], tost, ci95, t.angle_deg,
                   t.ci95_deg(), tolerance_deg, tost_alpha=alpha)


def seeds_for_equivalence(sd_deg: float, tolerance_deg: float, target: Target | None = None,
                          power: float = POWER, most: int = 100_000, alpha: float = ALPHA) -> int:
    """The fewest seeds with which a calibration whose true mean is the target is verified
    with probability ``power`` (TOST at ``alpha``: (t_(1-alpha) + t_power) se <= tolerance);
    ``most`` when even that many do not suffice (the target's own uncertainty can make it so).

    >>> seeds_for_equivalence(0.25, 0.423), seeds_for_equivalence(5.6, 2.0)
    (4, 51)
    >>> seeds_for_equivalence(0.25, 0.423, alpha=sequential_alpha(1))
    5
    """
    t = target or Target(0.0)
    z = stats.norm.ppf(1 - alpha) + stats.norm.ppf(power)
    floor = 0.0 if t.exact else t.sd_deg / math.sqrt(t.n)  # the target's own SE: n cannot beat it
    if z * floor >= tolerance_deg:
        return most
    # the normal approximation is a lower bound; step up from it with the t quantiles
    n = max(2, int(z**2 * sd_deg**2 / max(tolerance_deg**2 / 1.0 - (z * floor) ** 2, 1e-300) * 0.9))
    def enough(m):
        se, df = _se_df(sd_deg, m, t)
        return (stats.t.ppf(1 - alpha, df) + stats.t.ppf(power, df)) * se <= tolerance_deg

    while n <= most:
        if enough(n):
            while n > 2 and enough(n - 1):  # back to the fewest (the steps grow with n)
                n -= 1
            return n
        n += max(1, n // 200)
    return most


def seeds_for_half_width(sd_deg: float, half_width_deg: float, most: int = 100_000) -> int:
    """The fewest seeds whose 95 % t interval of the mean reaches ``half_width_deg`` each side
    at a seed scatter of ``sd_deg`` (taken as known: a planning figure, not a guarantee);
    ``most`` when even that many do not.

    >>> seeds_for_half_width(5.65, 2.0), seeds_for_half_width(3.2, 2.0), seeds_for_half_width(0.1, 2.0)
    (34, 13, 2)
    """
    n = max(2, int((stats.norm.ppf(0.975) * sd_deg / half_width_deg) ** 2))  # the normal bound
    while n <= most and ci95_half_width(sd_deg, n) > half_width_deg:
        n += max(1, n // 200)
    while n > 2 and ci95_half_width(sd_deg, n - 1) <= half_width_deg:
        n -= 1
    return min(n, most)


def resolvable_deg(sd_deg: float, n: int, target: Target | None = None, power: float = POWER,
                   alpha: float = ALPHA) -> float:
    """The smallest tolerance that ``n`` seeds verify with probability ``power`` (TOST at ``alpha``)."""
    if n < 2:
        return math.inf
    se, df = _se_df(sd_deg, n, target or Target(0.0))
    return float((stats.t.ppf(1 - alpha, df) + stats.t.ppf(power, df)) * se)


def best_attempt(attempts: Sequence[Mapping], target: float,
                 half_width_goal_deg: float | None = None) -> Mapping | None:
    """The verification a search stands by when it made several: the best verdict (with
    ``half_width_goal_deg``, first those whose 95 % CI half-width meets it), then the most
    heaps, then the mean nearest the target. A set cut short by the end of the budget does
    not displace an earlier, fuller one; every attempt stays in the summary.

    >>> a = [{"verdict": "consistent", "n_ok": 3, "mean_angle_deg": 42.7},
    ...      {"verdict": "rejected", "n_ok": 4, "mean_angle_deg": 43.1},
    ...      {"verdict": "rejected", "n_ok": 1, "mean_angle_deg": 38.5}]
    >>> best_attempt(a, 42.3)["mean_angle_deg"], best_attempt(a[1:], 42.3)["mean_angle_deg"]
    (42.7, 43.1)
    """
    def key(a: Mapping) -> tuple:
        width = a.get("ci95_half_width_deg")
        short = half_width_goal_deg is not None and not (width is not None and width <= half_width_goal_deg)
        mean = a.get("mean_angle_deg")
        return (short, VERDICTS.index(a["verdict"]), -int(a.get("n_ok") or 0),
                abs(mean - target) if mean is not None else math.inf)
    return min(attempts, key=key) if attempts else None


def attempts_text(attempts: Sequence[Mapping], chosen: Mapping | None) -> str:
    """Which of several verification sets a summary stands by, or "" for one set.

    >>> a = [{"iteration": 1, "verdict": "consistent", "n_ok": 3}, {"iteration": 4, "verdict": "rejected", "n_ok": 1}]
    >>> attempts_text(a, a[0])
    'the best of 2 verification sets, from iteration 1 (their verdicts in order: consistent, rejected; all in summary.json)'
    """
    if len(attempts) < 2 or chosen is None:
        return ""
    return (f"the best of {len(attempts)} verification sets, from iteration {chosen['iteration']} (their verdicts "
            f"in order: {', '.join(a['verdict'] for a in attempts)}; all in summary.json)")


def set_label(verdict: str) -> str:
    """What a verification makes of its parameter set: a calibration when the target is inside
    its interval (verified or consistent), else a candidate only.

    >>> set_label("consistent"), set_label("rejected")
    ('calibrated', 'candidate, not calibrated (rejected)')
    """
    return "calibrated" if verdict in ("verified", "consistent") else f"candidate, not calibrated ({verdict})"


def intervals_text(intervals: dict[str, dict], units: dict[str, str] | None = None) -> str:
    """``G = 0.080 [0.066, 0.094] J/m2, ...`` (a ``>`` or ``<`` marks an interval that runs
    to the end of the searched range).

    >>> intervals_text({"jkr_surface_energy": {"value": 0.08, "low": 0.066, "high": 0.094, "clipped": False}},
    ...                {"jkr_surface_energy": "J/m2"})
    'jkr_surface_energy = 0.08 [0.066, 0.094] J/m2'
    >>> intervals_text({"G": {"value": 0.17, "low": 0.17, "high": 0.17, "clipped": False, "off_target": True}})
    'G = 0.17 (no interval: the final model does not predict the target here)'
    """
    parts = []
    for name, iv in intervals.items():
        unit = (units or {}).get(name, "")
        if iv.get("off_target"):
            parts.append(f"{name} = {iv['value']:.4g}" + (f" {unit}" if unit else "")
                         + " (no interval: the final model does not predict the target here)")
            continue
        clip = " (to the edge of the searched range)" if iv.get("clipped") else ""
        parts.append(f"{name} = {iv['value']:.4g} [{iv['low']:.4g}, {iv['high']:.4g}]"
                     + (f" {unit}" if unit else "") + clip)
    return ", ".join(parts)
