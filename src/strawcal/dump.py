"""Read LIGGGHTS ``dump custom`` / ``write_dump custom`` files into arrays."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError


@dataclass(frozen=True)
class Snapshot:
    """One dump frame: the timestep and per-atom columns (SI units)."""

    timestep: int
    columns: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def __getitem__(self, key: str) -> np.ndarray:
        return self.columns[key]


def read_dump(path: str | Path) -> Snapshot:
    """Read the last frame of a dump file with at least ``x y z radius`` columns."""
    path = Path(path)
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError as exc:
        raise InputError(f"cannot read dump {str(path)!r}: {exc.strerror}") from None
    starts = [i for i, ln in enumerate(lines) if ln.startswith("ITEM: TIMESTEP")]
    if not starts:
        raise InputError(f"{str(path)!r} is not a LIGGGHTS dump (no 'ITEM: TIMESTEP' line)")
    block = lines[starts[-1]:]
    try:
        timestep = int(block[1])
        n = int(block[3])
        atoms_at = next(i for i, ln in enumerate(block) if ln.startswith("ITEM: ATOMS"))
    except (IndexError, ValueError, StopIteration):
        raise InputError(f"{str(path)!r}: malformed dump header") from None
    names = block[atoms_at].split()[2:]
    rows = block[atoms_at + 1: atoms_at + 1 + n]
    if len(rows) != n:
        raise InputError(f"{str(path)!r}: header says {n} atoms but {len(rows)} rows follow"
                         " (truncated dump)")
    try:
        data = np.loadtxt(rows, ndmin=2) if n else np.zeros((0, len(names)))
    except ValueError as exc:  # a row cut short or garbled, e.g. by a kill while writing
        raise InputError(f"{str(path)!r}: unreadable atom rows ({exc})") from None
    if data.shape[1] != len(names):
        raise InputError(f"{str(path)!r}: {data.shape[1]} values per row for {len(names)} columns")
    cols = {name: data[:, j] for j, name in enumerate(names)}
    for need in ("x", "y", "z", "radius"):
        if need not in cols:
            raise InputError(f"{str(path)!r}: dump lacks the {need!r} column")
    return Snapshot(timestep, cols)
