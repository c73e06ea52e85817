"""The run store and the evaluator that stages use to get responses.

A campaign lives in ``runs/<campaign>/``. Each simulation has the folder
``runs/<campaign>/runs/<run_id>/`` where ``run_id`` hashes its resolved inputs; a run is
finished when its ``result.json`` exists (written atomically as the last step). Rerunning
a stage reuses finished runs, reruns folders left without a result (a killed run), and
retries failed runs only with ``retry_failed``. One process at a time holds the campaign's
lock file.
"""

from __future__ import annotations

import fcntl
import hashlib
import importlib
import json
import math
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .config import Config
from .errors import CampaignLockedError, ConfigError
from .executors import make_executor
from .simulate import RESULT_NAME, RunResult, execute_run, prepare_run
from .store import atomic_write_json

FINISHED_OK = ("ok", "standing")


class CampaignLock:
    """An exclusive, non-blocking flock on ``<campaign>/.lock``."""

    def __init__(self, campaign_dir: Path):
        self.path = Path(campaign_dir) / ".lock"
        self._fh = None

    def __enter__(self):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "a+")
        try:
            fcntl.flock(self._fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._fh.seek(0)
            holder = self._fh.read().strip() or "another process"
            self._fh.close()
            raise CampaignLockedError(
                f"campaign {str(self.path.parent)!r} is in use by {holder}; wait for it to finish "
                "or stop it (finished runs are kept either way)") from None
        self._fh.seek(0)
        self._fh.truncate()
        self._fh.write(f"pid {os.getpid()}\n")
        self._fh.flush()
        return self

    def __exit__(self, *exc):
        if self._fh:
            fcntl.flock(self._fh, fcntl.LOCK_UN)
            self._fh.close()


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


def load_backend(spec: str) -> Callable[[dict[str, float], int], float]:
    """``python:MODULE:FUNCTION`` -> the callable f(parameters, seed) -> angle in degrees
    (or a dict with ``status``, ``reason`` and ``angle_deg``, e.g. for a standing column)."""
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


def run_task(task: Task) -> dict[str, Any]:
    """Execute one task into its run directory and return result.json's content."""
    out = Path(task.run_dir)
    if out.exists():
        shutil.rmtree(out)  # an unfinished folder from a killed run
    out.mkdir(parents=True)
    if task.backend == "liggghts":
        from .deck import RunSpec
        spec = RunSpec(task.parameters, task.seed, task.fidelity)
        return execute_run(task.config, spec, task.run_id, task.version, out, None,
                           task.render_views).to_json()
    fn = load_backend(task.backend)
    started = time.perf_counter()
    res = RunResult(status="ok", reason="", run_id=task.run_id, parameters=task.parameters,
                    seed=task.seed, fidelity=task.fidelity, run_dir=str(out),
                    liggghts_version=task.backend, angle_method=task.backend)
    try:
        answer = fn(dict(task.parameters), task.seed)
        if isinstance(answer, dict):  # {"status": "standing", "reason": ...} or {"angle_deg": ...}
            res.status = str(answer.get("status", "ok"))
            res.reason = str(answer.get("reason", ""))
            if res.status not in ("ok", "failed", "timeout", "unstable", "standing"):
                raise ValueError(f"returned unknown status {res.status!r}")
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
    """Turns design points into run results through the store and an executor."""

    def __init__(self, config: Config, campaign_dir: str | Path, *, fidelity: str = "quick",
                 jobs: int | None = None, executor: str = "local", scheduler: str | None = None,
                 backend: str = "liggghts", retry_failed: bool = False,
                 progress: Callable[[Progress, dict[str, Any] | None], None] | None = None,
                 render_views: bool = True):
        self.config = config
        self.campaign_dir = Path(campaign_dir)
        self.fidelity = fidelity
        self.jobs = jobs
        self.executor_kind = executor
        self.scheduler = scheduler
        self.backend = backend
        self.retry_failed = retry_failed
        self.progress = progress
        self.render_views = render_views
        config.fidelity(fidelity)
        if backend != "liggghts":
            load_backend(backend)

    def _ids(self, params: dict[str, float], seed: int) -> tuple[dict[str, float], str, str]:
        if self.backend == "liggghts":
            spec, run_id, version = prepare_run(self.config, params, seed, self.fidelity)
            return spec.parameters, run_id, version
        full = {**self.config.space.defaults(),
                **{self.config.space.factor(k).name: float(v) for k, v in params.items()}}
        self.config.space.validate_point(full)
        payload = json.dumps({"p": full, "seed": seed, "backend": self.backend}, sort_keys=True)
        return full, hashlib.sha256(payload.encode()).hexdigest()[:16], self.backend

    def evaluate(self, points: list[dict[str, float]], seeds: list[int], label: str) -> list[dict]:
        """Results (result.json dicts) for each point, in order; reuses finished runs."""
        if len(points) != len(seeds):
            raise ValueError("one seed per point")
        runs_dir = self.campaign_dir / "runs"
        runs_dir.mkdir(parents=True, exist_ok=True)
        results: list[dict | None] = [None] * len(points)
        todo: list[tuple[int, Task]] = []
        prog = Progress(label, len(points))
        for i, (p, s) in enumerate(zip(points, seeds, strict=True)):
            params, run_id, version = self._ids(p, s)
            run_dir = runs_dir / run_id
            done = _read_result(run_dir)
            if done is not None and (done["status"] in FINISHED_OK or not self.retry_failed):
                results[i] = done
                prog.done += 1
                prog.reused += 1
                prog.failed += done["status"] not in FINISHED_OK
                continue
            todo.append((i, Task(self.config, params, s, self.fidelity, str(run_dir), run_id,
                                 version, self.backend, self.render_views)))
        if self.progress:
            self.progress(prog, None)
        if todo:
            ex = make_executor(self.executor_kind, self.jobs, self.scheduler, self.config.slurm)
            try:
                for j, data in ex.map(run_task, [t for _, t in todo]):
                    i = todo[j][0]
                    results[i] = data
                    prog.done += 1
                    prog.failed += data["status"] not in FINISHED_OK
                    if self.progress:
                        self.progress(prog, data)
            finally:
                ex.close()
        return results  # type: ignore[return-value]


def _read_result(run_dir: Path) -> dict | None:
    path = run_dir / RESULT_NAME
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None  # torn or foreign file: the run is redone
