"""Read a responses CSV (design points and measured angles) for replay analyses.

Columns: one per factor, by code (``A``..``G``) or by name (``rolling_friction_straw_straw``),
natural units unless ``coded``; an ``angle`` column in degrees. Other columns (run,
point_type, ...) are kept. Rows whose angle is empty or NaN (failed runs) and rows flagged
``partly_standing`` (a lump whose angle averages a wall and a slope, ``strawcal.verdict``) are
dropped and listed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import InputError
from .space import ParameterSpace
from .tables import read_table
from .verdict import lump_note


@dataclass(frozen=True)
class Responses:
    """Design points (natural and coded, columns = factor codes) and their angles."""

    natural: pd.DataFrame
    coded: pd.DataFrame
    angle: np.ndarray
    extra: pd.DataFrame
    dropped: list[str]
    levels: dict[str, list[float]] | None = None  # per factor [low, high] a file was coded by


# columns a responses file may hold besides factors and the angle: what strawcal's own
# results.csv files and the paper's tables carry (kept in ``Responses.extra``)
OTHER_COLUMNS = ("run", "step", "std_order", "point_type", "block", "seed", "status", "reason",
                 "run_id", "run_dir", "angle_sd", "relative_error_percent", "note", "partly_standing")
CODED_SUFFIXES = ("c", "_coded")


def _classify(columns, space: ParameterSpace, path: Path) -> dict[str, tuple[str, str]]:
    """column -> (kind, code) with kind "natural", "coded", "angle" or "other"; an unknown
    column, or two columns for the same factor and kind, is an error naming them."""
    known = ParameterSpace.code_of_key()
    out: dict[str, tuple[str, str]] = {}
    seen: dict[tuple[str, str], str] = {}
    for col in columns:
        key = str(col).strip()
        if key == "angle":
            kind, code = "angle", ""
        elif key in OTHER_COLUMNS:
            kind, code = "other", key
        elif key in known:
            kind, code = "natural", known[key]
        elif any(key.endswith(sfx) and key[: -len(sfx)] in known for sfx in CODED_SUFFIXES):
            sfx = next(x for x in CODED_SUFFIXES if key.endswith(x) and key[: -len(x)] in known)
            kind, code = "coded", known[key[: -len(sfx)]]
        else:
            import difflib
            names = [*known, "angle", *OTHER_COLUMNS]
            close = difflib.get_close_matches(key, names, n=1, cutoff=0.6)
            raise InputError(
                f"{str(path)!r}: column {key!r} matches no factor" + (f" (did you mean {close[0]!r}?)" if close else "")
                + "; factor columns are the codes " + ", ".join(f.code for f in space.factors)
                + " or the names " + ", ".join(f.name for f in space.factors) + " (a suffix 'c' or '_coded'"
                " marks coded levels), the response is 'angle', and other allowed columns are "
                + ", ".join(OTHER_COLUMNS) + ". Rename or remove it.")
        if kind in ("natural", "coded"):
            if (kind, code) in seen:
                raise InputError(f"{str(path)!r}: columns {seen[(kind, code)]!r} and {key!r} both give the "
                                 f"{kind} levels of factor {code}; keep one of them.")
            seen[(kind, code)] = key
        out[col] = (kind, code)
    return out


def _flags(column: pd.Series, path: Path) -> np.ndarray:
    """A true/false column (strawcal writes ``True``/``False``; 1/0 and an empty cell, false,
    are accepted) as booleans; anything else is an error naming the line."""
    text = column.astype(str).str.strip().str.lower()
    truth = {"true": True, "1": True, "1.0": True, "false": False, "0": False, "0.0": False,
             "nan": False, "": False}
    bad = ~text.isin(list(truth))
    if bad.any():
        i = int(np.flatnonzero(bad.to_numpy())[0])
        raise InputError(f"{str(path)!r}: partly_standing on line {i + 2} is {column.iloc[i]!r}; write "
                         "True or False (1 or 0)")
    return text.map(truth).to_numpy(bool)


def read_responses(path: str | Path, space: ParameterSpace, *, coded: bool = False,
                   factors: list[str] | None = None, coded_limit=None,
                   own_levels: bool = False, two_level: bool = False) -> Responses:
    """Parse and validate a responses CSV against the parameter space.

    Every column must be a factor (natural or coded), the angle, or one of
    ``OTHER_COLUMNS``. Factor columns of known factors that are not wanted (not in ``space``
    or ``factors``) are an error too: nothing is silently left out. ``coded_limit`` bounds
    coded levels (+-1 for a two-level design, +-alpha for a CCD; a callable gets the
    number of factors). With ``own_levels`` a
    natural-unit file is coded by its own lowest and highest level per factor (a
    two-level screening replay), not by the config's ranges. With ``two_level`` every run
    must sit at a factor's low or high level, or at the centre of all of them (a screening
    design's centre point). An angle must lie strictly between 0 and 90 degrees.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"responses file {str(p)!r} does not exist")
    df = read_table(p)
    kinds = _classify(df.columns, space, p)
    use = "coded" if coded else "natural"
    if coded:  # with --coded a plain factor column holds coded levels unless a coded one exists
        has_coded = {code for kind, code in kinds.values() if kind == "coded"}
        kinds = {col: (("coded", code) if kind == "natural" and code not in has_coded else (kind, code))
                 for col, (kind, code) in kinds.items()}
    factor_cols = {code: col for col, (kind, code) in kinds.items() if kind == use}
    other_kind = {code for col, (kind, code) in kinds.items() if kind == ("natural" if coded else "coded")}
    if not coded and not factor_cols and other_kind:
        raise InputError(f"{str(p)!r} has only coded factor columns ({', '.join(sorted(other_kind))}); "
                         "pass --coded to read them")
    wanted = list(factors) if factors else [f.code for f in space.factors if f.code in factor_cols]
    wanted = [space.factor(c).code for c in wanted]
    unwanted = sorted(set(factor_cols) - set(wanted))
    if unwanted and not factors:
        raise InputError(f"{str(p)!r}: factor column(s) {', '.join(unwanted)} are not factors of this "
                         f"analysis ({', '.join(space.codes)}); remove them, or name the factors to use "
                         "with --factors.")
    missing = [c for c in wanted if c not in factor_cols]
    if "angle" not in [k for k, _ in kinds.values()]:
        missing.append("angle")
    if missing or not wanted:
        raise InputError(f"{str(p)!r} lacks the column(s) {', '.join(missing) or 'of any factor'}; "
                         f"it has {', '.join(map(str, df.columns))}. Name factor columns by code "
                         "(A-G) or name and the response 'angle'.")
    angle_col = next(col for col, (kind, _) in kinds.items() if kind == "angle")
    # the same factors' levels in the other units (Table 10 has C and Cc) are not read
    df = df.drop(columns=[col for col, (kind, _) in kinds.items()
                          if kind in ("natural", "coded") and kind != use])
    df = df.rename(columns={factor_cols[c]: c for c in wanted} | {angle_col: "angle"})
    if len(df) == 0:
        raise InputError(f"{str(p)!r} has a header but no rows; add one row per run")
    for col in [*wanted, "angle"]:
        values = pd.to_numeric(df[col], errors="coerce")
        bad = df[col].notna() & values.isna()
        if bad.any():
            rows = ", ".join(str(i + 2) for i in np.flatnonzero(bad.to_numpy())[:5])
            raise InputError(f"{str(p)!r}: column {col!r} has non-numeric cells (line {rows}); "
                             "use plain numbers (leave an angle empty for a failed run)")
        df[col] = values
    for col in wanted:
        if df[col].isna().any() or not np.isfinite(df[col]).all():
            lines = ", ".join(str(i + 2) for i in np.flatnonzero((df[col].isna() | ~np.isfinite(df[col])).to_numpy())[:5])
            raise InputError(f"{str(p)!r}: column {col!r} has empty or infinite cells (line {lines}); "
                             "every run needs finite levels")
    infinite = np.isinf(df["angle"])
    if infinite.any():
        lines = ", ".join(str(i + 2) for i in np.flatnonzero(infinite.to_numpy())[:5])
        raise InputError(f"{str(p)!r}: the angle is infinite on line {lines}; give a finite angle in "
                         "degrees, or leave the cell empty for a failed run")
    outside = (df["angle"] <= 0) | (df["angle"] >= 90)
    if outside.any():
        i = int(np.flatnonzero(outside.to_numpy())[0])
        raise InputError(f"{str(p)!r}: the angle {df['angle'].iloc[i]:g} on line {i + 2} is not an angle "
                         "of repose; give degrees strictly between 0 and 90, or leave the cell empty "
                         "for a failed run")
    if callable(coded_limit):
        coded_limit = coded_limit(len(wanted))
    if coded and coded_limit is not None:
        over = np.abs(df[wanted].to_numpy(float)) > coded_limit + 1e-6
        if over.any():
            i, j = map(int, np.argwhere(over)[0])
            raise InputError(f"{str(p)!r}: coded level {df[wanted[j]].iloc[i]:g} of {wanted[j]} on line "
                             f"{i + 2} lies outside +-{coded_limit:.5g} (the design's reach); coded levels "
                             "run from -1 (low) to +1 (high), or +-alpha for axial points. Fix the level,"
                             " or drop --coded if the file is in natural units.")
    nan_angle = df["angle"].isna().to_numpy()
    lump = _flags(df["partly_standing"], p) if "partly_standing" in df else np.zeros(len(df), bool)
    dropped = [f"line {i + 2}: " + ("empty angle" if nan_angle[i] else
                                    lump_note(df["angle"].iloc[i]))
               for i in np.flatnonzero(nan_angle | lump)]
    lines = np.flatnonzero(~(nan_angle | lump)) + 2
    df = df[~(nan_angle | lump)].reset_index(drop=True)
    sub = space.subset(wanted)
    levels = None
    if coded:
        c = df[wanted].astype(float)
        n = pd.DataFrame(sub.to_natural(c.to_numpy()), columns=wanted)
    else:
        n = df[wanted].astype(float)
        if own_levels:
            levels = {}
            for code in wanted:
                lo, hi = float(n[code].min()), float(n[code].max())
                if not lo < hi:
                    raise InputError(f"{str(p)!r}: factor {code} has the single level {lo:g}; a "
                                     "screening needs a low and a high level")
                levels[code] = [lo, hi]
                sub = sub.with_range(code, lo, hi)
        c = pd.DataFrame(sub.to_coded(n.to_numpy()), columns=wanted)
    if two_level:
        _check_two_level(c, lines, p, coded)
    extra = df.drop(columns=[col for col in df.columns if col in (*wanted, "angle")
                             or kinds.get(col, ("", ""))[0] == use])
    return Responses(n.reset_index(drop=True), c.reset_index(drop=True),
                     df["angle"].to_numpy(float), extra, dropped, levels)


def _check_two_level(coded: pd.DataFrame, lines: np.ndarray, path: Path, as_coded: bool) -> None:
    """Every row of a screening replay at -1 or +1 in each factor, or a centre point (all 0)."""
    x = coded.to_numpy(float)
    at_level = np.isclose(np.abs(x), 1.0, atol=1e-6)
    centre = np.isclose(x, 0.0, atol=1e-6).all(axis=1)
    bad = ~(at_level.all(axis=1) | centre)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        j = int(np.flatnonzero(~at_level[i])[0])
        unit = "coded level" if as_coded else "level (coded by the file's own low and high)"
        raise InputError(f"{str(path)!r}: line {lines[i]}: {coded.columns[j]} sits at {unit} "
                         f"{x[i, j]:.4g}; a screening design runs each factor at its low (-1) or high "
                         "(+1) level, or every factor at the centre (0) for a centre point. Fix the "
                         "level or analyse the file as the design it is.")
