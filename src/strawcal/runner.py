"""The one place that runs LIGGGHTS.

``run_liggghts`` starts ``liggghts -in in.repose`` in the run directory (argv list, never a
shell), with a wall-clock timeout, the LIGGGHTS log in ``log.liggghts`` and stdout/stderr in
``stdout.txt``. It never raises for a simulation that ran and failed: the outcome is a
``RunOutcome`` with a status and a reason. Only an unusable set-up (no binary) raises.
While LIGGGHTS runs, the log is read every ``WATCH_INTERVAL_S``: a run whose sphere count
shows a blow-up is stopped there, and a ``progress`` callback hears of each phase reached.
"""

from __future__ import annotations

import functools
import math
import os
import re
import select
import shutil
import signal
import subprocess
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from .errors import SimulationError

LOG_NAME = "log.liggghts"
_LIVE: set[subprocess.Popen] = set()  # running LIGGGHTS processes, killed by kill_all()
_LIVE_LOCK = threading.Lock()
STDOUT_NAME = "stdout.txt"
ENV_BINARY = "STRAWCAL_LIGGGHTS"


@dataclass(frozen=True)
class RunOutcome:
    """What happened to one LIGGGHTS process."""

    status: str                 # ok | failed | timeout | unstable
    reason: str
    returncode: int | None
    wall_time_s: float
    log_path: str
    phases: dict[str, dict[str, str]] = field(default_factory=dict)
    warnings: dict[str, int] = field(default_factory=dict)


def find_liggghts(executable: str | None = None) -> str:
    """Resolve the LIGGGHTS binary (argument, $STRAWCAL_LIGGGHTS, then ``liggghts`` on PATH)."""
    name = executable or os.environ.get(ENV_BINARY) or "liggghts"
    path = shutil.which(name)
    if path is None:
        where = (f"{name!r} is not an executable file" if os.sep in name and os.path.exists(name)
                 else f"{name!r} was not found" + ("" if os.sep in name else " on PATH"))
        raise SimulationError(
            f"LIGGGHTS executable {where}. Install it with "
            "`apt-get install -y liggghts` (Debian package, LIGGGHTS-PUBLIC 3.8.0) or point "
            f"${ENV_BINARY} at the binary."
        )
    return path


def liggghts_version(executable: str | None = None) -> str:
    """A version string for run ids: the Debian package version when known."""
    return _version_of(find_liggghts(executable))


@functools.lru_cache(maxsize=8)
def _version_of(path: str) -> str:
    try:
        out = subprocess.run(["dpkg-query", "-W", "-f=${Version}", "liggghts"], capture_output=True,
                             text=True, timeout=10)
        if out.returncode == 0 and out.stdout.strip() and path.startswith("/usr/bin/"):
            return f"LIGGGHTS-PUBLIC {out.stdout.strip()}"
    except (OSError, subprocess.SubprocessError):
        pass
    return f"liggghts at {path}"


_PHASE = re.compile(r"^STRAWCAL phase=(\w+)(.*)$")
_ERROR = re.compile(r"^ERROR[^:]*:\s*(.*)$")
_WARN = re.compile(r"^WARNING:\s*(.*)$")


def parse_log(text: str) -> tuple[dict[str, dict[str, str]], list[str], dict[str, int]]:
    """Phases printed by the deck, ERROR messages and counted WARNING kinds."""
    phases: dict[str, dict[str, str]] = {}
    errors: list[str] = []
    warnings: dict[str, int] = {}
    for line in text.splitlines():
        m = _PHASE.match(line)
        if m:
            phases[m.group(1)] = dict(kv.split("=", 1) for kv in m.group(2).split() if "=" in kv)
            continue
        m = _ERROR.match(line)
        if m:
            errors.append(m.group(1).strip())
            continue
        m = _WARN.match(line)
        if m:
            key = re.sub(r"\s*\(\./src/.*\)$", "", m.group(1)).strip()
            key = re.sub(r"[-+]?\d+(\.\d+)?", "#", key) or "(multi-line warning)"
            warnings[key] = warnings.get(key, 0) + 1
    return phases, errors, warnings


# spheres a run may drop out of the domain (``thermo_modify lost ignore``) before it counts as a
# blow-up, as a share of the most it held: of 670 healthy stored logs 664 lost none and the
# worst 0.58 % (a straw bouncing out; the bodies cut by the strike-off are not counted), the 6
# runs blown up by too large a step 93-97 % (benchmarks/lost_spheres.py, 2026-12-20)
LOST_SHARE_UNSTABLE = 0.05
_THERMO_ROW = re.compile(r"^\s*(\d+)\s+(\d+)\s+\S")
_DELETED = re.compile(r"Deleted \d+ atoms, new total = (\d+)")


class SphereLedger:
    """Spheres that vanished from the thermo output's atom count, fed one log line at a time.

    The deck ignores lost atoms, so a blow-up that throws spheres out of the domain shows
    only as a falling count. Deliberate removals are not counted: ``delete_atoms`` (which
    prints its new total) and the rest of each body it cut, which LIGGGHTS removes in the
    run that follows, before the deck's next phase line. Feed it one copy of the output
    (the log file, not the log and stdout together).
    """

    def __init__(self) -> None:
        self.lost = self.peak = 0
        self.step: int | None = None  # the last thermo row's step
        self.atoms: int | None = None  # and its atom count
        self._prev: int | None = None
        self._in_table = self._removing = False

    def feed(self, line: str) -> None:
        if line.split()[:2] == ["Step", "Atoms"]:
            self._in_table = True
        elif line.startswith("Loop time"):
            self._in_table = False
        elif m := _DELETED.search(line):
            self._prev, self._removing = int(m.group(1)), True
        elif line.startswith("STRAWCAL phase="):
            self._removing = False
        elif self._in_table and (m := _THERMO_ROW.match(line)):
            self.step = int(m.group(1))
            self.atoms = atoms = int(m.group(2))
            self.peak = max(self.peak, atoms)
            if self._prev is not None and atoms < self._prev and not self._removing:
                self.lost += self._prev - atoms
            self._prev = atoms

    @property
    def blown_up(self) -> bool:
        return blew_up(self.lost, self.peak)


def lost_spheres(log_text: str) -> tuple[int, int]:
    """Spheres lost from the atom count of a whole log, and the most it held (`SphereLedger`)."""
    ledger = SphereLedger()
    for line in log_text.splitlines():
        ledger.feed(line)
    return ledger.lost, ledger.peak


def blew_up(lost: int, peak: int) -> bool:
    """Whether a run that lost ``lost`` of the ``peak`` spheres it held counts as blown up."""
    return peak > 0 and lost > LOST_SHARE_UNSTABLE * peak


def _instability(text: str, phases: dict[str, dict[str, str]], log_text: str | None = None,
                 ) -> str | None:
    for ph in phases.values():
        for key in ("vrms", "top"):
            if key in ph:
                try:
                    v = float(ph[key])
                except ValueError:
                    return f"non-numeric {key} {ph[key]!r} in the log"
                if not math.isfinite(v):
                    return f"{key} became {ph[key]} (numerical blow-up)"
    if re.search(r"^\s*\d+\s+\d+\s+.*\b(nan|inf)\b", text, re.MULTILINE | re.IGNORECASE):
        return "thermo output contains nan/inf (numerical blow-up)"
    if "Lost atoms" in text:
        return "LIGGGHTS lost atoms"
    lost, peak = lost_spheres(text if log_text is None else log_text)
    if blew_up(lost, peak):
        why = (f"{lost} of {peak} spheres left the domain ({100 * lost / peak:.0f} %, more than "
               f"{100 * LOST_SHARE_UNSTABLE:g} %): the simulation blew up")
        if "time step way too large" in text:
            why += ("; LIGGGHTS warned that the time step is way too large (spheres move further "
                    "than their radius in one step): lower the fidelity's timestep_rayleigh_fraction")
        return why
    return None


def stored_instability(log_path: str | Path) -> str | None:
    """The blow-up that a stored run's log shows by this version's rules, or None (none, or no
    log to read). Runs stored before strawcal counted lost spheres were recorded ok with an
    angle measured on what was left; a campaign that reuses a run asks this first."""
    try:
        text = Path(log_path).read_text(errors="replace")
    except OSError:
        return None
    return _instability(text, parse_log(text)[0], text)


def tail(path: Path, n: int = 20) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-n:])
    except OSError:
        return ""


_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


@functools.lru_cache(maxsize=1)
def _libc():
    import ctypes
    import ctypes.util
    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    except OSError:  # pragma: no cover - not glibc/Linux
        return None


def _die_with_parent(parent_pid: int):
    """preexec_fn: the kernel SIGKILLs this child when the thread that started it dies
    (``PR_SET_PDEATHSIG``; kept across exec), so a SIGKILLed campaign leaves no LIGGGHTS
    behind. If the parent died before the call, exit at once."""
    libc = _libc()

    def setup():
        if libc is not None:
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        if os.getppid() != parent_pid:
            os._exit(137)
    return setup


def run_liggghts(run_dir: Path, deck_name: str, timeout_s: float, executable: str | None = None,
                 progress: Callable[[Progress], None] | None = None) -> RunOutcome:
    """Run one deck and classify the outcome (never raises for a failing simulation);
    ``progress`` hears of each phase it reaches (`Progress`)."""
    binary = find_liggghts(executable)
    run_dir = Path(run_dir)
    log_path = run_dir / LOG_NAME
    # no "-screen none": LIGGGHTS 3.8.0 then crashes printing while it reads an STL mesh
    argv = [binary, "-in", deck_name, "-log", LOG_NAME, "-echo", "none"]
    start = time.perf_counter()
    returncode: int | None = None
    timed_out = stopped = False
    watch = _LogWatch(log_path, progress)
    with open(run_dir / STDOUT_NAME, "wb") as out:
        try:
            proc = subprocess.Popen(argv, cwd=run_dir, stdout=out, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True,
                                    preexec_fn=_die_with_parent(os.getpid()))
        except OSError as exc:
            raise SimulationError(f"could not start {binary}: {exc}") from None
        with _LIVE_LOCK:
            _LIVE.add(proc)
        try:
            returncode = _wait(proc, timeout_s, watch)
            watch.poll()  # the phases of the last flush, for progress
        except subprocess.TimeoutExpired:
            timed_out = True
            _kill_group(proc)
        except _BlownUp:
            stopped = True
            _kill_group(proc)
        except BaseException:
            _kill_group(proc)  # Ctrl-C or a killed campaign must not leave LIGGGHTS running
            raise
        finally:
            with _LIVE_LOCK:
                _LIVE.discard(proc)
    wall = time.perf_counter() - start

    texts = {}
    for name in (LOG_NAME, STDOUT_NAME):
        try:
            texts[name] = (run_dir / name).read_text(errors="replace")
        except OSError:
            pass
    text = "".join(t + "\n" for t in texts.values())
    phases, errors, warnings = parse_log(text)
    log = str(log_path if log_path.exists() else run_dir / STDOUT_NAME)

    if timed_out:
        status, reason = "timeout", f"LIGGGHTS ran past the {timeout_s:g} s timeout and was killed"
    elif stopped:
        why = _instability(text, phases, texts.get(LOG_NAME, "")) or "the simulation blew up"
        status, reason = "unstable", (f"{why}; strawcal stopped LIGGGHTS at step {watch.ledger.step}, "
                                      f"{wall:.0f} s in, instead of running the deck to its end")
    elif errors:
        status, reason = "failed", f"LIGGGHTS error: {errors[0]}"
    elif returncode != 0:
        status, reason = "failed", f"LIGGGHTS exited with status {returncode}" + (
            " (killed by a signal)" if returncode is not None and returncode < 0 else "")
    elif (why := _instability(text, phases, texts.get(LOG_NAME, texts.get(STDOUT_NAME)))) is not None:
        status, reason = "unstable", why
    elif "done" not in phases:
        status, reason = "failed", "LIGGGHTS finished without reaching the end of the deck"
    else:
        status, reason = "ok", ""
    return RunOutcome(status, reason, returncode, wall, log, phases, warnings)


class _BlownUp(Exception):
    """Raised by `_wait` when the log being written shows a blow-up."""


@dataclass(frozen=True)
class Progress:
    """What a running simulation's log shows: a deck phase just reached (``phase``, with the
    fields of its ``STRAWCAL phase=`` line) or, with ``phase`` None, a heartbeat."""

    wall_s: float
    step: int | None            # the last thermo row's step
    atoms: int | None           # and its atom count
    phase: str | None = None
    fields: dict[str, str] = field(default_factory=dict)


class _LogWatch:
    """Follows the log LIGGGHTS writes (the deck flushes it at each thermo line, so that the
    long runs of the lift and the collapse are watched too; LIGGGHTS alone flushes at the end
    of each ``run``),
    counts its lost spheres, so that a blown-up run is stopped there instead of resting on
    with a few hundred spheres to the end of the deck, and tells ``progress`` of each phase
    line and, every `HEARTBEAT_S` without one, of the last step reached."""

    def __init__(self, path: Path, progress: Callable[[Progress], None] | None = None) -> None:
        self.path, self.ledger, self.progress = path, SphereLedger(), progress
        self.phase: str | None = None  # the last deck phase the log showed
        self._offset, self._partial = 0, b""
        self._start = self._said = time.perf_counter()
        self._said_step: int | None = None

    def poll(self) -> bool:
        """Read what the log gained since the last call; whether it shows a blow-up."""
        try:
            with open(self.path, "rb") as fh:
                fh.seek(self._offset)
                data = fh.read()
        except OSError:
            return False
        self._offset += len(data)
        *lines, self._partial = (self._partial + data).split(b"\n")
        now = time.perf_counter()
        for raw in lines:
            line = raw.decode(errors="replace")
            self.ledger.feed(line)
            if m := _PHASE.match(line):
                self.phase = m.group(1)
                if self.progress is not None:
                    self._tell(now, m.group(1), dict(kv.split("=", 1) for kv in m.group(2).split() if "=" in kv))
        if (self.progress is not None and now - self._said >= HEARTBEAT_S
                and self.ledger.step not in (None, self._said_step)):
            self._tell(now, None, {})
        return self.ledger.blown_up

    def _tell(self, now: float, phase: str | None, fields: dict[str, str]) -> None:
        self._said, self._said_step = now, self.ledger.step
        try:
            self.progress(Progress(now - self._start, self.ledger.step, self.ledger.atoms, phase, fields))
        except Exception:  # a closed terminal or pipe must not cost the simulation
            self.progress = None


_STAMP = re.compile(r"(?:finish time|Setting up run at) (\w{3} \w{3} +\d+ [\d:]{8} \d{4})")


def log_stamp(line: str):
    """The time stamp LIGGGHTS prints at the start and the end of every ``run`` (a datetime),
    or None for another line."""
    from datetime import datetime

    m = _STAMP.search(line)
    return datetime.strptime(" ".join(m.group(1).split()), "%a %b %d %H:%M:%S %Y") if m else None


def phase_wall_times(log_text: str) -> dict[str, float]:
    """Seconds from the log's first time stamp to each deck phase line (the last stamp before
    it: LIGGGHTS stamps the start and the end of every ``run``), and ``"end"`` to its last
    stamp. Whole seconds, as LIGGGHTS prints them."""
    first = last = None
    out: dict[str, float] = {}
    for line in log_text.splitlines():
        if (t := log_stamp(line)) is not None:
            last = t
            first = first or last
        elif (m := _PHASE.match(line)) and last is not None:
            out.setdefault(m.group(1), (last - first).total_seconds())
    if last is not None:
        out["end"] = (last - first).total_seconds()
    return out


def log_position(log_path: str | Path) -> tuple[str | None, int | None]:
    """The last deck phase a (running) run's log shows, and the last step it printed."""
    watch = _LogWatch(Path(log_path))
    watch.poll()
    return watch.phase, watch.ledger.step


WATCH_INTERVAL_S = 2.0  # how often a running simulation's log is read for a blow-up
HEARTBEAT_S = 60.0  # the longest a progress callback waits for news while the steps advance


def _wait(proc: subprocess.Popen, timeout_s: float, watch: _LogWatch | None = None) -> int:
    """Wait for the process, waking the moment it exits (a pidfd on Linux; Popen.wait's
    polling, which sleeps up to 50 ms at a time, elsewhere), and every `WATCH_INTERVAL_S` to
    read ``watch``'s log: raises `_BlownUp` when it shows a blow-up."""
    deadline = time.monotonic() + timeout_s
    try:
        fd = os.pidfd_open(proc.pid)
    except (AttributeError, OSError):
        fd = None
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise subprocess.TimeoutExpired(proc.args, timeout_s)
            step = min(left, WATCH_INTERVAL_S) if watch is not None else left
            if fd is not None:
                if select.select([fd], [], [], step)[0]:
                    return proc.wait()
            else:
                try:
                    return proc.wait(timeout=step)
                except subprocess.TimeoutExpired:
                    pass
            if watch is not None and watch.poll():
                raise _BlownUp
    finally:
        if fd is not None:
            os.close(fd)


def kill_all() -> int:
    """Kill every LIGGGHTS process this interpreter started that is still running (for a
    SIGTERM'd campaign: LIGGGHTS runs in its own session and would otherwise go on)."""
    with _LIVE_LOCK:
        procs = list(_LIVE)
    for p in procs:
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
    return len(procs)


def _kill_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    proc.wait()
