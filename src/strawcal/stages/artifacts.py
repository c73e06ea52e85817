"""Typed stage artifacts: what each stage writes to ``<stage>/summary.json`` and the next
stage, verification, the report, the material database and the Makefile read.

Each summary is a frozen, versioned dataclass. ``write`` and ``read`` are the only code that
touches summary.json: a stage returns its summary object, and a consumer calls
``CCDSummary.read(folder)`` and gets the same type back, or a one-line ``InputError`` that
says what is missing, corrupt or from another schema version, and how to remake it.
Nested parts that only the report displays (ANOVA rows, the target family, ...) stay plain
JSON mappings; everything another stage consumes is a field.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from enum import Enum, StrEnum
from pathlib import Path
from typing import Any, ClassVar, TypeVar

from ..errors import InputError
from ..store import atomic_write_json, json_safe

SCHEMA_VERSION = 2
SUMMARY = "summary.json"

T = TypeVar("T", bound="StageSummary")


class RunStatus(StrEnum):
    """How one simulation (or replayed row) ended."""

    OK = "ok"
    STANDING = "standing"      # the column did not collapse: a valid outcome, no angle
    FAILED = "failed"
    TIMEOUT = "timeout"
    UNSTABLE = "unstable"
    REPLAYED = "replayed"      # a row of a responses file

    @property
    def finished(self) -> bool:
        """A finished outcome (not redone by ``--retry-failed``)."""
        return self in (RunStatus.OK, RunStatus.STANDING, RunStatus.REPLAYED)

    @classmethod
    def of(cls, value: str) -> RunStatus:
        try:
            return cls(value)
        except ValueError:
            raise InputError(f"unknown run status {value!r}; known: "
                             + ", ".join(s.value for s in cls)) from None


@dataclass(frozen=True)
class StageSummary:
    """Base of every stage summary: ``stage`` and ``schema`` are written with the fields."""

    STAGE: ClassVar[str] = ""
    COMMAND: ClassVar[str] = ""   # the command that makes it, for messages

    def to_json(self) -> dict[str, Any]:
        data = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return json_safe({"stage": self.STAGE, "schema": SCHEMA_VERSION,
                          **{k: _plain(v) for k, v in data.items()}})

    def write(self, out_dir: Path) -> Path:
        path = Path(out_dir) / SUMMARY
        atomic_write_json(path, self.to_json())
        return path

    @classmethod
    def from_json(cls: type[T], data: dict[str, Any], where: str = "") -> T:
        where = where or f"a {cls.STAGE} summary"
        if not isinstance(data, dict) or data.get("stage") != cls.STAGE:
            got = data.get("stage") if isinstance(data, dict) else type(data).__name__
            raise InputError(f"{where} is a {got!r} summary, not a {cls.STAGE!r} one; point --from "
                             f"at the output folder of `strawcal {cls.COMMAND}`")
        if data.get("schema") != SCHEMA_VERSION:
            raise InputError(f"{where} was written by another strawcal version (schema "
                             f"{data.get('schema', 1)}, this one reads {SCHEMA_VERSION}); rerun "
                             f"`strawcal {cls.COMMAND}` (finished runs are reused)")
        fields = {f.name: f for f in dataclasses.fields(cls)}
        missing = [n for n, f in fields.items() if n not in data and f.default is dataclasses.MISSING
                   and f.default_factory is dataclasses.MISSING]
        if missing:
            raise InputError(f"{where} lacks {', '.join(missing)}; rerun `strawcal {cls.COMMAND}`")
        values = {n: data[n] for n in fields if n in data}
        return cls(**cls._decode(values))

    @classmethod
    def _decode(cls, values: dict[str, Any]) -> dict[str, Any]:
        return values

    @classmethod
    def read(cls: type[T], stage_dir: Path) -> T:
        path = Path(stage_dir) / SUMMARY
        if not path.is_file():
            raise InputError(f"{cls.STAGE} results not found at {str(path)!r}; run `strawcal "
                             f"{cls.COMMAND}` first or point --from at its output folder")
        try:
            data = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(f"{str(path)!r} cannot be read as a summary ({exc}); rerun "
                             f"`strawcal {cls.COMMAND}`") from None
        return cls.from_json(data, str(path))

    @classmethod
    def exists(cls, stage_dir: Path) -> bool:
        return (Path(stage_dir) / SUMMARY).is_file()


def _plain(v: Any) -> Any:
    if isinstance(v, Enum):
        return v.value
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: _plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    return v


@dataclass(frozen=True)
class Optimum:
    """A calibrated point a model proposes (CCD, PSO-BP's recommended model, BO)."""

    model: str
    reachable: bool
    parameters: dict[str, float] = field(default_factory=dict)   # by factor name, natural units
    predicted_angle_deg: float | None = None
    message: str = ""
    rule: str = ""
    inside_design_region: bool = True
    details: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Optimum:
        return cls(**{f.name: d[f.name] for f in dataclasses.fields(cls) if f.name in d})


@dataclass(frozen=True)
class PBSummary(StageSummary):
    STAGE: ClassVar[str] = "pb"
    COMMAND: ClassVar[str] = "run-pb"

    source: str
    coding: str                          # how the levels were coded (config ranges, file, coded)
    factors: dict[str, dict[str, Any]]   # code -> {name, low, high}: the ranges screened
    n_runs: int
    n_used: int
    n_standing: int
    alpha: float
    effects: dict[str, float]
    coefficients_coded: dict[str, float]
    p_values: dict[str, float]
    ranking: list[str]
    significant: list[str]
    r2: float
    adj_r2: float
    model: dict[str, float]
    dropped: list[str] = field(default_factory=list)
    narrowed: list[dict[str, Any]] = field(default_factory=list)
    replication: dict[str, Any] = field(default_factory=dict)   # N, how chosen, noise, power, cost
    curvature: dict[str, float] | None = None                   # with centre points
    n_partly_standing: int = 0           # lumps with an angle, left out of the fit (``dropped``)


@dataclass(frozen=True)
class SteepestSummary(StageSummary):
    STAGE: ClassVar[str] = "steepest"
    COMMAND: ClassVar[str] = "steepest"

    source: str
    target_angle_deg: float
    factors: list[str]
    mode: str
    factor_choice: str
    best_step: int
    best_angle_deg: float
    best_relative_error_percent: float
    at_path_end: bool
    ccd_region: dict[str, dict[str, float]]   # code -> {center, half_range}
    steps: list[dict[str, Any]]
    dropped: list[str] = field(default_factory=list)
    replicates: int = 1                       # runs per step (the step's angle is their mean)


@dataclass(frozen=True)
class CCDSummary(StageSummary):
    STAGE: ClassVar[str] = "ccd"
    COMMAND: ClassVar[str] = "ccd"

    source: str
    target_angle_deg: float
    factors: list[str]
    factor_names: dict[str, str]
    region: dict[str, dict[str, float]]   # code -> {center, half_range, low, high}
    design: dict[str, Any]                # the data's alpha, its kind, the search region
    stationary_point: dict[str, Any]
    n_runs: int
    n_used: int
    r2: float
    adj_r2: float
    pred_r2: float | None                 # None (null): undefined, a run has leverage 1
    press: float | None
    cv_percent: float
    adeq_precision: float
    std_dev: float
    mean: float
    lack_of_fit: dict[str, Any]
    coefficients_coded: dict[str, float]
    coefficients_natural: dict[str, float]
    equation_coded: str
    equation_natural: str
    optimum: Optimum
    warnings: list[str] = field(default_factory=list)
    region_adjustments: list[str] = field(default_factory=list)
    dropped: list[str] = field(default_factory=list)
    replication: dict[str, Any] = field(default_factory=dict)   # N, how chosen, noise, power, cost

    @classmethod
    def _decode(cls, values):
        return {**values, "optimum": Optimum.from_json(values["optimum"])}

    def pred_r2_text(self, digits: int = 4) -> str:
        """The predicted R2 for a line of text, or "undefined" (a run with leverage 1)."""
        v = self.pred_r2
        return "undefined" if v is None or v != v else f"{v:.{digits}f}"


@dataclass(frozen=True)
class SurrogateSummary(StageSummary):
    STAGE: ClassVar[str] = "pso-bp"
    COMMAND: ClassVar[str] = "pso-bp"

    source: str
    target_angle_deg: float
    seed: int
    factors: list[str]
    factor_names: list[str]
    n_runs: int
    normalisation: dict[str, list[float]]
    split: dict[str, list[int]]           # empty, like the next three, without a network
    settings: dict[str, Any]
    best_epoch: int | None
    metrics: dict[str, dict[str, float]]
    cross_validation: dict[str, dict[str, float]]
    recommended_model: str
    recommendation_rule: str
    optimum: Optimum
    optimum_pso_bp: Optimum | None        # None when too few runs to train the network
    model_file: str | None                # relative to the stage folder
    wall_time_s: float
    dropped: list[str] = field(default_factory=list)
    network_note: str = ""                # why the network was not trained ("" when it was)

    @classmethod
    def _decode(cls, values):
        bp = values["optimum_pso_bp"]
        return {**values, "optimum": Optimum.from_json(values["optimum"]),
                "optimum_pso_bp": Optimum.from_json(bp) if bp is not None else None}


@dataclass(frozen=True)
class VerifyRun:
    seed: int
    status: RunStatus
    angle_deg: float | None
    reason: str = ""
    run_dir: str = ""


@dataclass(frozen=True)
class VerifySummary(StageSummary):
    STAGE: ClassVar[str] = "verify"
    COMMAND: ClassVar[str] = "verify"

    source: str                           # the stage folder whose optimum was verified
    model: str
    parameters: dict[str, float]
    seeds: list[int]
    target_angle_deg: float
    predicted_angle_deg: float | None
    runs: list[VerifyRun]
    n_ok: int
    mean_angle_deg: float | None = None
    sd_angle_deg: float | None = None
    relative_error_percent: float | None = None
    verdict: str = "rejected"             # verified | consistent | rejected (strawcal.verdict)
    ci95_deg: list[float] | None = None   # of the mean
    tolerance_deg: float | None = None
    tolerance_percent: float | None = None
    equivalence: dict[str, Any] = field(default_factory=dict)   # the whole test
    seeds_needed: int | None = None       # for verification with power 0.8 at this sd
    # per calibrated factor: the values (along the surrogate's profile through the optimum)
    # predicted within the verification's 95 % CI half-width of the target
    parameter_intervals: dict[str, dict[str, Any]] = field(default_factory=dict)

    @classmethod
    def _decode(cls, values):
        runs = [VerifyRun(**{**r, "status": RunStatus.of(r["status"])}) for r in values["runs"]]
        return {**values, "runs": runs}


@dataclass(frozen=True)
class BOSummary(StageSummary):
    STAGE: ClassVar[str] = "bo"
    COMMAND: ClassVar[str] = "calibrate --method bo"

    factors: list[str]
    target_angle_deg: float
    tolerance_deg: float
    tolerance_percent: float
    budget: int
    batch: int
    simulations_used: int
    n_failed: int
    success: bool
    verification: dict[str, Any] | None
    parameters: dict[str, float] | None
    noise: dict[str, Any]
    verification_design: dict[str, Any]
    attempts: list[dict[str, Any]]
    identifiability: dict[str, Any]
    ranges: dict[str, list[float]]
    optimum: Optimum | None = None
    parameter_intervals: dict[str, dict[str, Any]] = field(default_factory=dict)

    @classmethod
    def _decode(cls, values):
        opt = values.get("optimum")
        return {**values, "optimum": Optimum.from_json(opt) if opt else None}


@dataclass(frozen=True)
class MFBOSummary(StageSummary):
    STAGE: ClassVar[str] = "mfbo"
    COMMAND: ClassVar[str] = "calibrate --method mfbo"

    factors: list[str]
    fidelities: list[str]                 # low first, the verifying (highest) last
    costs: dict[str, float]
    target_angle_deg: float
    tolerance_deg: float
    budget: float
    cost_used: float
    per_fidelity: dict[str, dict[str, float]]
    ci_half_width_goal_deg: float
    success: bool                         # verified or consistent at the goal's CI width
    rho: float
    noise: dict[str, Any]
    verification: dict[str, Any] | None
    attempts: list[dict[str, Any]]
    parameters: dict[str, float] | None
    parameter_intervals: dict[str, dict[str, Any]] = field(default_factory=dict)
    optimum: Optimum | None = None
    # set when the search stopped because the target lies outside what the highest fidelity
    # reaches in the box: side, bound95_deg, parameters, n_measured (n_tried), bounds_to_widen
    out_of_range: dict[str, Any] | None = None

    @classmethod
    def _decode(cls, values):
        opt = values.get("optimum")
        return {**values, "optimum": Optimum.from_json(opt) if opt else None}


def out_of_range_sentence(o: dict[str, Any], target: float, fidelity: str) -> str:
    """What ``out_of_range`` says, for the log, the CLI and the report."""
    most = "at most" if o["side"] == "above" else "at least"
    where = ", ".join(f"{k} = {v:.4g}" for k, v in o["parameters"].items())
    tried = o.get("n_tried", o.get("n_measured", 0))
    runs = (f"; {o['n_measured']} {fidelity} runs there gave {o['measured_mean_deg']:.2f} deg" if o.get("n_measured")
            else "; not measured there")
    if tried > o.get("n_measured", 0):
        runs += f", {tried - o.get('n_measured', 0)} more gave no angle"

    fix = f"widen {', '.join(o['bounds_to_widen'])} or calibrate another factor"
    return (f"the target {target:g} deg lies {o['side']} what {fidelity} reaches in the search ranges: "
            f"{most} {o['bound95_deg']:.2f} deg (95 % band of the model, at {where}{runs}); {fix}")


STAGES: dict[str, type[StageSummary]] = {
    c.STAGE: c for c in (PBSummary, SteepestSummary, CCDSummary, SurrogateSummary, VerifySummary,
                         BOSummary, MFBOSummary)}


def read_optimum(stage_dir: Path) -> tuple[Optimum, str]:
    """The optimum of a CCD, PSO-BP or BO folder (whichever summary it holds), and its stage."""
    path = Path(stage_dir) / SUMMARY
    try:
        stage = json.loads(path.read_text()).get("stage") if path.is_file() else None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        stage = None
    cls = {"ccd": CCDSummary, "pso-bp": SurrogateSummary, "bo": BOSummary,
           "mfbo": MFBOSummary}.get(stage, CCDSummary)
    s = cls.read(stage_dir)
    if s.optimum is None:
        raise InputError(f"{stage_dir} holds no optimum to verify (the search verified nothing)")
    return s.optimum, cls.STAGE
