"""Atomic files, staged stage folders and the run store of a campaign.

The run store is ``<campaign>/runs/<run_id>/``: a run is finished when its ``result.json``
exists (written atomically, last); a retried failure moves to
``<campaign>/runs/failed-attempts/<run_id>/<k>/`` with its log. One process at a time
holds the campaign's lock (``CampaignLock``).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

from .errors import CampaignLockedError, InputError


def atomic_write_text(path: Path, text: str) -> None:
    """Write text to path atomically (temp file in the same folder, fsync, rename)."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write bytes to path atomically (temp file in the same folder, fsync, rename)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def json_safe(obj: Any) -> Any:
    """Non-finite floats become None (strict JSON); numpy scalars and arrays become Python."""
    import math

    import numpy as np
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, np.ndarray):
        obj = obj.tolist()
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    return obj


def atomic_write_json(path: Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=_jsonable) + "\n")


def _jsonable(o: Any):
    try:
        import numpy as np
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
    except ImportError:  # pragma: no cover
        pass
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


STAGE_FILE_SUFFIXES = (".csv", ".json", ".png", ".pt", ".md", ".html", ".txt")


def _stage_folder_or_empty(path: Path) -> bool:
    """True when ``path`` holds nothing but the flat files a stage writes."""
    return all(p.is_file() and p.suffix in STAGE_FILE_SUFFIXES for p in path.iterdir())


def missing_dirs(folder: Path) -> list[Path]:
    """``folder`` and its ancestors that do not exist yet, innermost first."""
    folder = Path(folder)
    return [p for p in (folder, *folder.parents) if not p.exists()]


def remove_empty(folders: list[Path]) -> None:
    """Remove ``folders`` (innermost first) while they are empty: what a command made and
    then did not use, so that bad input leaves nothing behind."""
    with contextlib.suppress(OSError):
        for p in folders:
            p.rmdir()


@contextlib.contextmanager
def staged_dir(out: Path, *, keep_failed: bool = True):
    """A stage's output folder, made whole or not at all.

    The stage writes into ``.<name>.partial`` beside ``out``; when it returns, that folder
    replaces ``out`` (two renames), so readers see the previous complete outputs or the
    new ones, never a mix. When it raises, the partial outputs become ``<name>.failed/``
    (its results.csv lists the runs and their reasons) and ``out`` is left as it was; a
    stage that raises before writing anything, or with ``keep_failed=False`` (a replay, whose
    outputs come from its input file alone), leaves no ``.failed`` folder and keeps the one
    of an earlier attempt.
    A folder that holds anything a stage does not write is refused, never replaced.

    >>> import tempfile
    >>> root = Path(tempfile.mkdtemp())
    >>> with staged_dir(root / "pb") as tmp:
    ...     _ = (tmp / "summary.json").write_text("{}")
    >>> sorted(p.name for p in root.iterdir())
    ['pb']
    >>> (root / "ccd.failed").mkdir(); _ = (root / "ccd.failed" / "results.csv").write_text("run")
    >>> for out in (root / "ccd", root / "new" / "ccd"):
    ...     try:
    ...         with staged_dir(out):
    ...             raise ValueError("bad input")
    ...     except ValueError:
    ...         pass
    >>> sorted(p.name for p in root.iterdir()), (root / "ccd.failed" / "results.csv").exists()
    (['ccd.failed', 'pb'], True)
    """
    out = Path(out)
    if out.exists() and (not out.is_dir() or not _stage_folder_or_empty(out)):
        raise InputError(f"output folder {str(out)!r} holds files that are not a stage's outputs "
                         "(sub-folders or other kinds); it would be replaced. Give --out an empty "
                         "or a new folder.")
    made = missing_dirs(out.parent)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.partial")
    failed = out.with_name(f"{out.name}.failed")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        yield tmp
    except BaseException:
        if keep_failed and any(tmp.iterdir()):
            shutil.rmtree(failed, ignore_errors=True)
            tmp.rename(failed)
        else:  # nothing worth keeping (bad input): an earlier failed attempt stays, the
            shutil.rmtree(tmp)  # folders made for this one go
            remove_empty(made)
        raise
    old = out.with_name(f".{out.name}.old")
    shutil.rmtree(old, ignore_errors=True)
    if out.exists():
        out.rename(old)
    tmp.rename(out)
    shutil.rmtree(old, ignore_errors=True)
    shutil.rmtree(failed, ignore_errors=True)


# ------------------------------------------------------------------------ run store

RESULT_NAME = "result.json"
FINISHED_OK = ("ok", "standing")
FAILED_ATTEMPTS = "failed-attempts"


def read_result(run_dir: Path) -> dict | None:
    """A finished run's result.json, or None (missing, torn or foreign: the run is redone)."""
    path = Path(run_dir) / RESULT_NAME
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None


def stored_results(folders: list[Path]) -> list[Path]:
    """The result.json files of campaign folders (``runs/*/``) or folders of ``strawcal
    simulate --out`` folders (``*/``), in name order per folder; a folder with none is an
    InputError naming it."""
    files = []
    for folder in map(Path, folders):
        found = sorted(folder.glob(f"runs/*/{RESULT_NAME}")) + sorted(folder.glob(f"*/{RESULT_NAME}"))
        if not found:
            raise InputError(f"no runs in {folder}: give a campaign folder (runs/*/{RESULT_NAME}) "
                             f"or a folder of `strawcal simulate --out` folders (*/{RESULT_NAME})")
        files += found
    return files


def clear_run_dir(out: Path) -> None:
    """Make way for a run in ``out``: a recorded (failed) result moves to the failed
    attempts, with its log; an unfinished folder of a killed run is removed."""
    out = Path(out)
    if not out.exists():
        return
    if (out / RESULT_NAME).is_file():
        keep = out.parent / FAILED_ATTEMPTS / out.name
        k = 1
        while (keep / str(k)).exists():
            k += 1
        keep.mkdir(parents=True, exist_ok=True)
        out.rename(keep / str(k))
    else:
        shutil.rmtree(out)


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
