"""What a campaign has done and is doing, read from its folder (``strawcal status``).

It never takes the campaign's lock: a running campaign keeps it. The evaluator keeps a
journal of the batch it runs (``progress.json``, rewritten atomically after every run); the
stages' folders say which stages are done (``summary.json``), running (``.<stage>.partial``)
or failed (``<stage>.failed``); the run store says which runs are finished and which have a
folder but no result yet (running, or left by a killed campaign and redone when it resumes).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from .errors import InputError, StrawcalError
from .runner import LOG_NAME, log_position
from .stages.artifacts import (
    STAGES,
    BOSummary,
    CCDSummary,
    MFBOSummary,
    PBSummary,
    StageSummary,
    SteepestSummary,
    SurrogateSummary,
    VerifySummary,
)
from .store import RESULT_NAME, atomic_write_json
from .verdict import Verdict

JOURNAL = "progress.json"
LATEST = 8  # finished runs the journal keeps
_TABLES = ("results.csv", "history.csv")


def write_journal(campaign_dir: Path, prog, latest: list[dict[str, Any]], *, fidelity: str,
                  jobs: int | None) -> None:
    """The journal of the batch ``prog`` (a ``campaign.Progress``) and the latest finished runs."""
    eta = prog.eta_s
    fresh = prog.done - prog.reused
    Path(campaign_dir).mkdir(parents=True, exist_ok=True)
    atomic_write_json(Path(campaign_dir) / JOURNAL, {
        "pid": os.getpid(), "label": prog.label, "fidelity": fidelity, "jobs": jobs,
        "total": prog.total, "done": prog.done, "failed": prog.failed, "reused": prog.reused,
        "started_at": time.time() - (time.monotonic() - prog.started), "updated_at": time.time(),
        "eta_s": eta, "wall_per_run_s": (time.monotonic() - prog.started) / fresh if fresh > 0 else None,
        "latest": latest[-LATEST:]})


def journal_entry(result: dict[str, Any]) -> dict[str, Any]:
    """What the journal keeps of a finished run."""
    return {"run_id": result.get("run_id", ""), "status": result.get("status", ""),
            "angle_deg": result.get("angle_deg"), "seed": result.get("seed"),
            "fidelity": result.get("fidelity"), "wall_time_s": result.get("wall_time_s"),
            "bulk_density_kg_m3": result.get("bulk_density_kg_m3"), "packing": result.get("phases", {}).get(
                "lifted") is None and result.get("angle_deg") is None and result.get("status") == "ok",
            "reason": (result.get("reason") or "")[:120], "finished_at": time.time()}


def lock_holder(campaign_dir: Path) -> int | None:
    """The pid that holds the campaign's lock now, or None; read from /proc/locks (the lock
    is never taken, not even to test it), else from the pid the holder wrote into it."""
    path = Path(campaign_dir) / ".lock"
    if not path.is_file():
        return None
    try:
        ino = path.stat().st_ino
        for line in Path("/proc/locks").read_text().splitlines():
            parts = line.split()
            if len(parts) > 5 and parts[1] == "FLOCK" and parts[5].rsplit(":", 1)[-1] == str(ino):
                return int(parts[4])
        return None
    except (OSError, ValueError):
        pass
    try:  # no /proc/locks: the pid written into the lock file, if that process lives
        pid = int(path.read_text().split()[1])
        os.kill(pid, 0)
        return pid
    except (OSError, ValueError, IndexError):
        return None


def _headline(s: StageSummary) -> str:
    def verdict(equivalence: dict[str, Any] | None) -> str:  # the verdict line the CLI and report print
        return Verdict.from_json(equivalence).sentence() if equivalence else "no verification"
    lines: dict[type, Callable[[Any], str]] = {
        PBSummary: lambda s: f"significant: {', '.join(s.significant) or 'none'} (R2 {s.r2:.3f})",
        SteepestSummary: lambda s: f"best step {s.best_step}: {s.best_angle_deg:.2f} deg",
        CCDSummary: lambda s: f"R2 {s.r2:.3f}, predicted R2 {s.pred_r2_text(3)}",
        SurrogateSummary: lambda s: f"recommended {s.recommended_model}",
        VerifySummary: lambda s: verdict(s.equivalence),
        BOSummary: lambda s: f"{s.simulations_used} simulations; {verdict((s.verification or {}).get('equivalence'))}",
        MFBOSummary: lambda s: f"cost {s.cost_used:.0f}; {verdict((s.verification or {}).get('equivalence'))}",
    }
    return lines[type(s)](s)


@dataclass
class StageState:
    name: str
    state: str                   # done, running, interrupted, failed, or "" (not started)
    runs: dict[str, int] = field(default_factory=dict)   # status -> count in its table
    headline: str = ""


@dataclass
class CampaignStatus:
    folder: Path
    holder: int | None
    journal: dict[str, Any] | None
    stages: list[StageState]
    finished: dict[str, int]     # status -> count in the run store
    unfinished: list[tuple[str, float, str]]  # (run id, seconds since its deck was written, where its log is)
    packings: int
    failed_attempts: int
    now: float = field(default_factory=time.time)

    @property
    def running(self) -> bool:
        return self.holder is not None

    def to_json(self) -> dict[str, Any]:
        return {**asdict(self), "folder": str(self.folder), "running": self.running}


def _table_counts(stage_dir: Path) -> dict[str, int]:
    for name in _TABLES:
        if (stage_dir / name).is_file():
            try:
                t = pd.read_csv(stage_dir / name, usecols=["status"])
            except (ValueError, OSError, pd.errors.ParserError):
                return {}
            return {str(k): int(v) for k, v in t["status"].value_counts().items()}
    return {}


def _stage(folder: Path, name: str, cls: type[StageSummary], running: bool) -> StageState:
    done, partial, failed = folder / name, folder / f".{name}.partial", folder / f"{name}.failed"
    if partial.is_dir():
        return StageState(name, "running" if running else "interrupted", _table_counts(partial))
    if cls.exists(done):
        try:
            return StageState(name, "done", _table_counts(done), _headline(cls.read(done)))
        except StrawcalError as exc:
            return StageState(name, "unreadable", {}, str(exc))
    if failed.is_dir():
        return StageState(name, "failed", _table_counts(failed), f"outputs kept in {failed}")
    return StageState(name, "")


def campaign_status(folder: Path) -> CampaignStatus:
    """The status of the campaign in ``folder`` (it must exist)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"no campaign folder {str(folder)!r}; give the name a campaign ran under "
                         "(--name) or its folder (--out)")
    holder = lock_holder(folder)
    journal = None
    if (folder / JOURNAL).is_file():
        try:
            journal = json.loads((folder / JOURNAL).read_text())
        except (OSError, ValueError):
            journal = None
    stages = [_stage(folder, name, cls, holder is not None) for name, cls in STAGES.items()]
    finished: dict[str, int] = {}
    unfinished: list[tuple[str, float]] = []
    now = time.time()
    # the run store, the shared packings and the fill-only runs of the density match
    homes = [folder / "runs", folder / "packings", *sorted((folder / "density").glob("*/"))]
    for home in homes:
        if not home.is_dir():
            continue
        for run in home.iterdir():
            if not run.is_dir() or run.name.startswith("failed-"):
                continue
            res = run / RESULT_NAME
            if res.is_file():
                if home.name == "runs":
                    try:
                        st = json.loads(res.read_text()).get("status", "?")
                    except (OSError, ValueError):
                        st = "unreadable"
                    finished[st] = finished.get(st, 0) + 1
            else:
                deck = run / "in.repose"
                started = deck.stat().st_mtime if deck.is_file() else run.stat().st_mtime
                unfinished.append((run.relative_to(folder).as_posix(), now - started, _where(run / LOG_NAME)))
    packings = sum(1 for p in (folder / "packings").glob("*/" + RESULT_NAME)) if (folder / "packings").is_dir() else 0
    attempts = sum(1 for _ in (folder / "runs" / "failed-attempts").glob("*/*")) \
        if (folder / "runs" / "failed-attempts").is_dir() else 0
    return CampaignStatus(folder, holder, journal, stages, finished, sorted(unfinished, key=lambda u: u[1]),
                          packings, attempts, now)


def _where(log: Path) -> str:
    """How far an unfinished run's log has got: "past lifted, step 115217", "step 14001" or ""."""
    phase, step = log_position(log)
    return ", ".join(x for x in (f"past {phase}" if phase else "", f"step {step}" if step is not None else "") if x)


def _dur(s: float | None) -> str:
    if s is None or not math.isfinite(s):
        return "--"
    s = max(0, int(round(s)))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else f"{m}m{sec:02d}s" if m else f"{sec}s"


def status_text(st: CampaignStatus) -> str:
    """The status as a person reads it in a terminal."""
    out = [f"campaign {st.folder}: " + (f"RUNNING (pid {st.holder} holds its lock)" if st.running
                                         else "not running (no process holds its lock)")]
    j = st.journal
    if j:
        age = st.now - j.get("updated_at", st.now)
        live = st.running and j.get("done", 0) < j.get("total", 0)
        eta = j.get("eta_s")
        eta_now = max(0.0, eta - age) if (eta is not None and live) else None
        per = j.get("wall_per_run_s")
        out.append(f"{'now' if live else 'last batch'}: {j['label']} at {j.get('fidelity')}: "
                   f"{j['done']}/{j['total']} done ({j['failed']} failed, {j['reused']} reused)"
                   + (f", ETA {_dur(eta_now)}" if live else "")
                   + (f", a run done every {per:.1f} s with {j.get('jobs') or '?'} at a time" if per else "")
                   + f"; updated {_dur(age)} ago")
        for e in reversed(j.get("latest", [])[-5:]):
            bulk = e.get("bulk_density_kg_m3")
            what = (f"{e['angle_deg']:.2f} deg" if e.get("angle_deg") is not None
                    else f"shared packing, fill {bulk:.1f} kg/m3" if e.get("packing") and bulk is not None
                    else (e.get("reason") or "")[:70])
            wall = f", {e['wall_time_s']:.0f} s" if e.get("wall_time_s") is not None else ""
            out.append(f"  {e['run_id'][:8]} seed {e.get('seed')} {e['status']}: {what}{wall}")
    out.append("stages:")
    for s in st.stages:
        runs = ", ".join(f"{v} {k}" for k, v in sorted(s.runs.items()))
        out.append((f"  {s.name:<9} {s.state or '-':<12}" + (f" runs: {runs}" if runs else "")
                    + (f"  {s.headline}" if s.headline else "")).rstrip())
    fin = ", ".join(f"{v} {k}" for k, v in sorted(st.finished.items())) or "none"
    out.append(f"run store: {sum(st.finished.values())} finished ({fin}); {st.packings} shared packings; "
               f"{st.failed_attempts} failed attempts kept")
    if st.unfinished:
        label = "running" if st.running else "left unfinished (redone when the campaign resumes)"
        out.append(f"{len(st.unfinished)} {label}: " + ", ".join(
            f"{rid} ({_dur(age)}{'; ' + where if where else ''})" for rid, age, where in st.unfinished[:6])
            + (" ..." if len(st.unfinished) > 6 else ""))
    return "\n".join(out)
