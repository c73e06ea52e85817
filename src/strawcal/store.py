"""Atomic files, run directories and (for campaigns) the results store."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any


def atomic_write_text(path: Path, text: str) -> None:
    """Write text to path atomically (temp file in the same folder, fsync, rename)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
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


@contextlib.contextmanager
def staged_dir(out: Path):
    """A stage's output folder, made whole or not at all.

    The stage writes into ``.<name>.partial`` beside ``out``; when it returns, that folder
    replaces ``out`` (two renames), so readers see the previous complete outputs or the
    new ones, never a mix. When it raises, the partial outputs become ``<name>.failed/``
    (its results.csv lists the runs and their reasons) and ``out`` is left as it was.
    A folder that holds anything a stage does not write is refused, never replaced.

    >>> import tempfile
    >>> root = Path(tempfile.mkdtemp())
    >>> with staged_dir(root / "pb") as tmp:
    ...     _ = (tmp / "summary.json").write_text("{}")
    >>> sorted(p.name for p in root.iterdir())
    ['pb']
    """
    import shutil

    from .errors import InputError

    out = Path(out)
    if out.exists() and (not out.is_dir() or not _stage_folder_or_empty(out)):
        raise InputError(f"output folder {str(out)!r} holds files that are not a stage's outputs "
                         "(sub-folders or other kinds); it would be replaced. Give --out an empty "
                         "or a new folder.")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.partial")
    failed = out.with_name(f"{out.name}.failed")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(failed, ignore_errors=True)
        tmp.rename(failed)
        raise
    old = out.with_name(f".{out.name}.old")
    shutil.rmtree(old, ignore_errors=True)
    if out.exists():
        out.rename(old)
    tmp.rename(out)
    shutil.rmtree(old, ignore_errors=True)
    shutil.rmtree(failed, ignore_errors=True)
