"""The evaluator that stages use to get responses, over the run store (``strawcal.store``).

A campaign lives in ``runs/<campaign>/``. Each simulation has the folder
``runs/<campaign>/runs/<run_id>/`` where ``run_id`` hashes its resolved inputs; a run is
finished when its ``result.json`` exists (written atomically as the last step). Rerunning
a stage reuses finished runs, reruns folders left without a result (a killed run), and
retries failed runs only with ``retry_failed`` (the failed attempt is kept).
"""

from __future__ import annotations

import hashlib
import importlib
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .config import Config
from .errors import ConfigError
from .executors import make_executor
from .runner import LOG_NAME, stored_instability
from .simulate import RESULT_NAME, RunResult, execute_run, prepare_run
from .store import FINISHED_OK, CampaignLock, atomic_write_json, clear_run_dir, read_result  # noqa: F401


@dataclass
class Progress:
    """Counts for a batch; ``report`` is called after each finished run."""

    label: str
    total: int
    done: int = 0
    failed: int = 0
    reused: int = 0
    started: float = field(default_factory=time.monotonic)

    @property
    def eta_s(self) -> float | None:
        fresh = self.done - self.reused
        if fresh <= 0:
            return None
        per = (time.monotonic() - self.started) / fresh
        return per * (self.total - self.done)


def load_backend(spec: str) -> Callable[..., float]:
    """``python:MODULE:FUNCTION`` -> the callable f(parameters, seed) -> angle in degrees
    (or a dict with ``status``, ``reason`` and ``angle_deg``, e.g. for a standing column).
    A function with a ``fidelity`` keyword gets the run's fidelity (multi-fidelity stand-ins)."""
    parts = spec.split(":")
    if len(parts) != 3 or parts[0] != "python" or not parts[1] or not parts[2]:
        raise ConfigError(f"--backend {spec!r} must be 'liggghts' or 'python:MODULE:FUNCTION'")
    try:
        module = importlib.import_module(parts[1])
    except ImportError as exc:
        raise ConfigError(f"--backend {spec!r}: cannot import {parts[1]!r} ({exc})") from None
    fn = getattr(module, parts[2], None)
    if not callable(fn):
        raise ConfigError(f"--backend {spec!r}: {parts[1]}.{parts[2]} is not a callable")
    return fn


def takes_fidelity(fn) -> bool:
    """Whether a Python backend accepts a ``fidelity`` keyword."""
    import inspect
    try:
        return "fidelity" in inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False


@dataclass
class Task:
    """One unit of work handed to an executor (picklable for Dask)."""

    config: Config
    parameters: dict[str, float]
    seed: int
    fidelity: str
    run_dir: str
    run_id: str
    version: str
    backend: str
    render_views: bool = True
    phase: str = "full"
    packing_id: str | None = None
    packing_dir: str | None = None


def run_task(task: Task) -> dict[str, Any]:
    """Execute one task into its run directory and return result.json's content."""
    out = Path(task.run_dir)
    clear_run_dir(out)
    out.mkdir(parents=True)
    if task.backend == "liggghts":
        from .deck import RunSpec
        spec = RunSpec(task.parameters, task.seed, task.fidelity, task.phase, task.packing_id)
        return execute_run(task.config, spec, task.run_id, task.version, out, None,
                           task.render_views and task.phase != "pack",
                           Path(task.packing_dir) if task.packing_dir else None).to_json()
    fn = load_backend(task.backend)
    started = time.perf_counter()
    res = RunResult(status="ok", reason="", run_id=task.run_id, parameters=task.parameters,
                    seed=task.seed, fidelity=task.fidelity, run_dir=str(out),
                    liggghts_version=task.backend, angle_method=task.backend)
    try:
        answer = (fn(dict(task.parameters), task.seed, fidelity=task.fidelity) if takes_fidelity(fn)
                  else fn(dict(task.parameters), task.seed))
        if isinstance(answer, dict):  # {"status": "standing", "reason": ...} or {"angle_deg": ...}
            res.status = str(answer.get("status", "ok"))
            res.reason = str(answer.get("reason", ""))
            if res.status not in ("ok", "failed", "timeout", "unstable", "standing"):
                raise ValueError(f"returned unknown status {res.status!r}")
            if "image" in answer:  # the views' flank angles, as `measure_views` gives them
                if not isinstance(answer["image"], dict):
                    raise ValueError(f"returned image {answer['image']!r}, not a dict of views")
                res.image = answer["image"]
            answer = answer.get("angle_deg")
        if res.status == "ok":
            value = float(answer)
            if not math.isfinite(value):
                raise ValueError(f"returned {value}")
            res.angle_deg, res.angle_sd_deg = value, 0.0
    except Exception as exc:  # a backend's failure is data, like a crashed simulation
        res.status, res.reason = "failed", f"backend raised {type(exc).__name__}: {exc}"
    res.wall_time_s = time.perf_counter() - started
    data = res.to_json()
    atomic_write_json(out / RESULT_NAME, data)
    return data


class Evaluator:
    """Turns design points into run results through the store and an executor.

    With the LIGGGHTS backend it first resolves the particle density (``strawcal.density``;
    cached in ``<campaign>/density``), and with shared packings on (``shared_packings``, by
    default ``campaign.shared_packings``) it fills each seed's packing once into
    ``<campaign>/packings/<packing_id>/`` and starts every point of that seed from it.
    """

    def __init__(self, config: Config, campaign_dir: str | Path, *, fidelity: str = "quick",
                 jobs: int | None = None, executor: str = "local", scheduler: str | None = None,
                 backend: str = "liggghts", retry_failed: bool = False,
                 progress: Callable[[Progress, dict[str, Any] | None], None] | None = None,
                 render_views: bool = True, shared_packings: bool | None = None,
                 log: Callable[[str], None] | None = None):
        self.config = config
        self.base_config = config
        self.density = None  # strawcal.density.DensityMatch once resolved
        self.shared_packings = (config.campaign.shared_packings if shared_packings is None
                                else bool(shared_packings)) and backend == "liggghts"
        self.log = log
        self.campaign_dir = Path(campaign_dir)
        self.fidelity = fidelity
        self.jobs = jobs
        self.executor_kind = executor
        self.scheduler = scheduler
        self.backend = backend
        self.retry_failed = retry_failed
        self.progress = progress
        self.render_views = render_views
        self._latest: list[dict[str, Any]] = []  # the latest finished runs, for the journal
        config.fidelity(fidelity)
        if backend != "liggghts":
            load_backend(backend)

    def at_fidelity(self, fidelity: str, *, shared_packings: bool | None = None) -> Evaluator:
        """An evaluator with this one's store, executor, backend and settings at ``fidelity``
        (its own density match), with shared packings as given (default: this one's)."""
        return Evaluator(self.base_config, self.campaign_dir, fidelity=fidelity, jobs=self.jobs,
                         executor=self.executor_kind, scheduler=self.scheduler, backend=self.backend,
                         retry_failed=self.retry_failed, progress=self.progress,
                         render_views=self.render_views, log=self.log,
                         shared_packings=self.shared_packings if shared_packings is None else shared_packings)

    def resolve_density(self) -> Config:
        """The config with the particle density of its density mode at this fidelity (fill-only
        runs on first use in a bulk-matched campaign; cached)."""
        if self.density is None and self.backend == "liggghts":
            from .density import resolve_density
            self.config, self.density = resolve_density(
                self.base_config, self.fidelity, self.campaign_dir / "density",
                jobs=self.jobs or os.cpu_count() or 1, log=self.log)
        return self.config

    def _ids(self, params: dict[str, float], seed: int,
             packing_id: str | None = None) -> tuple[dict[str, float], str, str]:
        if self.backend == "liggghts":
            phase = "lift" if packing_id else "full"
            spec, run_id, version = prepare_run(self.config, params, seed, self.fidelity,
                                                phase=phase, packing_id=packing_id)
            return spec.parameters, run_id, version
        full = {**self.config.space.defaults(),
                **{self.config.space.factor(k).name: float(v) for k, v in params.items()}}
        self.config.space.validate_point(full)
        key = {"p": full, "seed": seed, "backend": self.backend}
        if takes_fidelity(load_backend(self.backend)):  # a multi-fidelity stand-in: runs differ by it
            key["fidelity"] = self.fidelity
        payload = json.dumps(key, sort_keys=True)
        return full, hashlib.sha256(payload.encode()).hexdigest()[:16], self.backend

    def evaluate(self, points: list[dict[str, float]], seeds: list[int], label: str) -> list[dict]:
        """Results (result.json dicts) for each point, in order; reuses finished runs."""
        if len(points) != len(seeds):
            raise ValueError("one seed per point")
        self.resolve_density()
        packings = self.ensure_packings(sorted(set(seeds)), label) if self.shared_packings else {}
        runs_dir = self.campaign_dir / "runs"
        runs_dir.mkdir(parents=True, exist_ok=True)
        results: list[dict | None] = [None] * len(points)
        todo: list[tuple[int, Task]] = []
        prog = Progress(label, len(points))
        for i, (p, s) in enumerate(zip(points, seeds, strict=True)):
            packing = packings.get(s)
            params, run_id, version = self._ids(p, s, packing["run_id"] if packing else None)
            run_dir = runs_dir / run_id
            done = _rechecked(run_dir, read_result(run_dir))
            if done is not None and (done["status"] in FINISHED_OK or not self.retry_failed):
                results[i] = done
                prog.done += 1
                prog.reused += 1
                prog.failed += done["status"] not in FINISHED_OK
                continue
            if packing is not None and packing["status"] != "ok":
                results[i] = _failed_by_packing(run_dir, run_id, params, s, self.fidelity, packing)
                prog.done += 1
                prog.failed += 1
                continue
            todo.append((i, Task(self.config, params, s, self.fidelity, str(run_dir), run_id,
                                 version, self.backend, self.render_views,
                                 "lift" if packing else "full",
                                 packing["run_id"] if packing else None,
                                 packing["run_dir"] if packing else None)))
        self._run(todo, results, prog)
        return results  # type: ignore[return-value]

    def ensure_packings(self, seeds: list[int], label: str = "") -> dict[int, dict[str, Any]]:
        """The shared packing of each seed (result.json of its "pack" run), filled where it is
        missing; stored in ``<campaign>/packings/<packing_id>/``."""
        cfg = self.resolve_density()
        home = self.campaign_dir / "packings"
        home.mkdir(parents=True, exist_ok=True)
        out: dict[int, dict[str, Any]] = {}
        todo: list[tuple[int, Task]] = []
        for s in seeds:
            spec, pid, version = prepare_run(cfg, {}, s, self.fidelity, phase="pack")
            done = _rechecked(home / pid, read_result(home / pid))
            if done is not None and (done["status"] == "ok" or not self.retry_failed):
                out[s] = done
                continue
            todo.append((s, Task(cfg, spec.parameters, s, self.fidelity, str(home / pid), pid, version,
                                 self.backend, False, "pack")))
        prog = Progress(f"{label} packings".strip(), len(seeds), done=len(out), reused=len(out))
        found: list[dict | None] = [None] * len(todo)
        self._run(list(enumerate(t for _, t in todo)), found, prog)
        for (s, _), data in zip(todo, found, strict=True):
            out[s] = data
        return out

    def _report(self, prog: Progress, data: dict[str, Any] | None) -> None:
        """Progress to the callback, and to the journal that ``strawcal status`` reads."""
        from .status import journal_entry, write_journal
        if data is not None:
            self._latest.append(journal_entry(data))
        try:
            write_journal(self.campaign_dir, prog, self._latest, fidelity=self.fidelity,
                          jobs=self.jobs or os.cpu_count())
        except OSError:  # pragma: no cover - a full disk must not stop the campaign
            pass
        if self.progress:
            self.progress(prog, data)

    def _run(self, todo: list[tuple[int, Task]], results: list, prog: Progress) -> None:
        self._report(prog, None)
        if not todo:
            return
        ex = make_executor(self.executor_kind, self.jobs, self.scheduler, self.config.slurm)
        try:
            for j, data in ex.map(run_task, [t for _, t in todo]):
                results[todo[j][0]] = data
                prog.done += 1
                prog.failed += data["status"] not in FINISHED_OK
                self._report(prog, data)
        finally:
            ex.close()


def _rechecked(run_dir: Path, done: dict[str, Any] | None) -> dict[str, Any] | None:
    """A stored run about to be reused, checked again against this version's blow-up rules
    (``runner.stored_instability``): one recorded ok (or standing) whose log shows a blow-up
    is recorded ``unstable`` in its own folder, so it counts as failed and ``--retry-failed``
    redoes it."""
    if done is None or done.get("status") not in FINISHED_OK:
        return done
    why = stored_instability(run_dir / LOG_NAME)
    if why is None:
        return done
    angle = done.get("angle_deg")
    was = f"recorded {done['status']}" + (f" at {angle:.2f} deg" if isinstance(angle, (int, float)) else "")
    done = {**done, "status": "unstable", "angle_deg": None,
            "reason": f"{why} (found when the run was reused: strawcal "
                      f"{done.get('strawcal_version', '?')} had {was}; log: {run_dir / LOG_NAME})"}
    atomic_write_json(run_dir / RESULT_NAME, done)
    return done


def _failed_by_packing(run_dir: Path, run_id: str, params: dict[str, float], seed: int,
                       fidelity: str, packing: dict[str, Any]) -> dict[str, Any]:
    """A point whose shared packing failed is a failed run of its own, recorded with the
    packing's reason and log (``--retry-failed`` redoes both)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    res = RunResult(status="failed", reason=f"its shared packing {packing['run_id']} failed: "
                    f"{packing['reason']}", run_id=run_id, parameters=params, seed=seed,
                    fidelity=fidelity, run_dir=str(run_dir), log_path=packing.get("log_path", ""),
                    packing_id=packing["run_id"])
    data = res.to_json()
    atomic_write_json(run_dir / RESULT_NAME, data)
    return data
