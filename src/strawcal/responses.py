"""Read a responses CSV (design points and measured angles) for replay analyses.

Columns: one per factor, by code (``A``..``G``) or by name (``rolling_friction_straw_straw``),
natural units unless ``coded``; an ``angle`` column in degrees. Other columns (run,
point_type, ...) are kept. Rows whose angle is empty or NaN (failed runs) are dropped and
listed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import InputError
from .space import ParameterSpace


@dataclass(frozen=True)
class Responses:
    """Design points (natural and coded, columns = factor codes) and their angles."""

    natural: pd.DataFrame
    coded: pd.DataFrame
    angle: np.ndarray
    extra: pd.DataFrame
    dropped: list[str]


def read_responses(path: str | Path, space: ParameterSpace, *, coded: bool = False,
                   factors: list[str] | None = None) -> Responses:
    """Parse and validate a responses CSV against the parameter space."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"responses file {str(p)!r} does not exist")
    try:
        df = pd.read_csv(p)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise InputError(f"{str(p)!r} is not a readable CSV: {exc}") from None
    rename = {}
    for col in df.columns:
        key = str(col).strip()
        for f in space.factors:
            if key in (f.code, f.name):
                rename[col] = f.code
    if coded:
        # a file with both natural and coded columns (like Table 10: C and Cc) uses the coded
        coded_cols = {col: f.code for col in df.columns for f in space.factors
                      if str(col).strip() in (f"{f.code}c", f"{f.code}_coded", f"{f.name}_coded")}
        for col, code in coded_cols.items():
            rename = {k: v for k, v in rename.items() if v != code}
            rename[col] = code
        df = df.drop(columns=[c for c in df.columns if c not in rename and
                              str(c).strip() in {f.code for f in space.factors}])
    df = df.rename(columns=rename)
    present = [f.code for f in space.factors if f.code in df.columns]
    wanted = factors or present
    missing = [c for c in wanted if c not in df.columns]
    if "angle" not in df.columns:
        missing.append("angle")
    if missing or not wanted:
        raise InputError(f"{str(p)!r} lacks the column(s) {', '.join(missing) or 'of any factor'}; "
                         f"it has {', '.join(map(str, df.columns))}. Name factor columns by code "
                         "(A-G) or name and the response 'angle'.")
    for col in [*wanted, "angle"]:
        values = pd.to_numeric(df[col], errors="coerce")
        bad = df[col].notna() & values.isna()
        if bad.any():
            rows = ", ".join(str(i + 2) for i in np.flatnonzero(bad.to_numpy())[:5])
            raise InputError(f"{str(p)!r}: column {col!r} has non-numeric cells (line {rows}); "
                             "use plain numbers (leave an angle empty for a failed run)")
        df[col] = values
    for col in wanted:
        if df[col].isna().any():
            raise InputError(f"{str(p)!r}: column {col!r} has empty cells; every run needs its levels")
    nan_angle = df["angle"].isna() | ~np.isfinite(df["angle"])
    dropped = [f"line {i + 2}" for i in np.flatnonzero(nan_angle.to_numpy())]
    df = df[~nan_angle].reset_index(drop=True)
    sub = space.subset(wanted)
    if coded:
        c = df[wanted].astype(float)
        n = pd.DataFrame(sub.to_natural(c.to_numpy()), columns=wanted)
    else:
        n = df[wanted].astype(float)
        c = pd.DataFrame(sub.to_coded(n.to_numpy()), columns=wanted)
    extra = df.drop(columns=[*wanted, "angle"])
    return Responses(n.reset_index(drop=True), c.reset_index(drop=True),
                     df["angle"].to_numpy(float), extra, dropped)
