"""Bench measurements -> DEM inputs (paper section 2.2), with outlier screening.

One kind of measurement per CSV, replicate trials as rows; units are part of the column
names and are checked:

| kind | columns | result |
|---|---|---|
| moisture | ``W1_g, W2_g, W3_g`` (dish, dish + wet, dish + dried) or ``moisture_percent`` | MC % = (W2 - W3) / (W2 - W1) x 100 |
| bulk_density | ``m1_kg, m2_kg`` (full, empty) and ``V_m3`` or ``V_l``, or ``density_kg_m3`` | rho = (m1 - m2) / V |
| friction | ``angle_deg`` and optional ``pair`` (straw-straw, straw-steel) and ``type`` (static, rolling) | mu = tan(theta) |
| restitution | ``H1_mm, H2_mm`` (drop, rebound) and optional ``pair`` | e = sqrt(H2 / H1) |

Other columns are refused, except labels named ``trial``, ``sample`` or ``note``, and so
is a quantity given two ways (``moisture_percent`` beside the masses, say).

Outliers: a value whose modified z-score 0.6745 |x - median| / MAD exceeds 3.5
(Iglewicz and Hoaglin) is flagged and left out of the reported mean; both means are given.
This catches entries like Table 3's 11.21 among densities near 45.8.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .errors import InputError
from .tables import read_table

OUTLIER_Z = 3.5
KINDS = ("moisture", "bulk_density", "friction", "restitution")
PAIRS = ("straw-straw", "straw-steel")


@dataclass(frozen=True)
class Summary:
    """One measured quantity over replicate trials."""

    quantity: str
    unit: str
    mean: float
    sd: float | None  # None for a single trial: one value has no spread to state
    n: int
    mean_all: float
    outliers: list[dict] = field(default_factory=list)
    values: list[float] = field(default_factory=list)
    rule: str = f"modified z-score > {OUTLIER_Z} (median/MAD) left out of the mean"


def screen(values: np.ndarray, quantity: str, unit: str, rows: list[int]) -> Summary:
    v = np.asarray(values, float)
    med = float(np.median(v))
    mad = float(np.median(np.abs(v - med)))
    if mad > 0:
        z = 0.6745 * np.abs(v - med) / mad
    else:
        z = np.where(np.abs(v - med) > 0, np.inf, 0.0)
    keep = z <= OUTLIER_Z
    kept = v[keep]
    out = [{"line": rows[i], "value": float(v[i]), "modified_z": float(z[i])}
           for i in np.flatnonzero(~keep)]
    return Summary(quantity, unit, float(kept.mean()), float(kept.std(ddof=1)) if kept.size > 1 else None,
                   int(kept.size), float(v.mean()), out, [float(x) for x in v])


def _need(df: pd.DataFrame, cols: list[str], path: Path) -> None:
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)}; it has "
                         f"{', '.join(map(str, df.columns))}")


def _numeric(df: pd.DataFrame, cols: list[str], path: Path) -> pd.DataFrame:
    for c in cols:
        vals = pd.to_numeric(df[c], errors="coerce")
        bad = np.flatnonzero(vals.isna().to_numpy())
        if bad.size:
            cell = df[c].iloc[bad[0]]
            what = "the cell is empty" if pd.isna(cell) else f"{cell!r} is not a number"
            raise InputError(f"{path}: column {c!r} line {bad[0] + 2}: {what}; give a number")
        df[c] = vals
    return df


def _rule(ok: np.ndarray, msg: str, path: Path) -> None:
    bad = np.flatnonzero(~np.asarray(ok))
    if bad.size:
        raise InputError(f"{path}: line {bad[0] + 2}: {msg}")


# the columns each kind reads, the alternatives it reads one of, and label columns it keeps
# out of the numbers; any other column is refused rather than ignored
COLUMNS = {
    "moisture": {"moisture_percent", "W1_g", "W2_g", "W3_g"},
    "bulk_density": {"density_kg_m3", "m1_kg", "m2_kg", "V_m3", "V_l"},
    "friction": {"angle_deg", "pair", "type"},
    "restitution": {"H1_mm", "H2_mm", "pair"},
}
EITHER = {
    "moisture": [({"moisture_percent"}, {"W1_g", "W2_g", "W3_g"})],
    "bulk_density": [({"density_kg_m3"}, {"m1_kg", "m2_kg", "V_m3", "V_l"}), ({"V_m3"}, {"V_l"})],
}
LABELS = ("trial", "sample", "note")


def _check_columns(df: pd.DataFrame, kind: str, path: Path) -> None:
    cols = set(df.columns)
    extra = [c for c in df.columns if c not in COLUMNS[kind] and c not in LABELS]
    if extra:
        raise InputError(f"{path}: column {extra[0]!r} is not read by a {kind} measurement (it reads "
                         f"{', '.join(sorted(COLUMNS[kind]))}); remove it or fix its name, or if it "
                         f"only labels the rows, call it {', '.join(LABELS[:-1])} or {LABELS[-1]}")
    for one, other in EITHER.get(kind, []):
        if cols & one and cols & other:
            raise InputError(f"{path}: columns {', '.join(sorted(cols & (one | other)))} give the {kind} "
                             "two ways; keep one of them")


def detect_kind(df: pd.DataFrame) -> str:
    cols = set(df.columns)
    for kind in ("moisture", "bulk_density", "restitution", "friction"):  # pair, type: shared, not telling
        if cols & (COLUMNS[kind] - {"pair", "type"}):
            return kind
    raise InputError("cannot tell the kind of measurement from the columns "
                     f"{', '.join(map(str, df.columns))}; see `strawcal lab --help` for the column names")


def analyse(path: str | Path, kind: str | None = None) -> list[Summary]:
    """Read a bench CSV and summarise it (one Summary, or one per pair/type for friction)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path} does not exist")
    df = read_table(path, str(path), skipinitialspace=True)
    df.columns = [str(c).strip() for c in df.columns]
    if df.empty:
        raise InputError(f"{path} has no rows")
    kind = kind or detect_kind(df)
    if kind not in KINDS:
        raise InputError(f"unknown kind {kind!r}; use one of {', '.join(KINDS)}")
    _check_columns(df, kind, path)
    rows = list(range(2, len(df) + 2))
    if kind == "moisture":
        if "moisture_percent" in df.columns:
            df = _numeric(df, ["moisture_percent"], path)
            v = df["moisture_percent"].to_numpy()
            _rule((v >= 0) & (v < 100), "moisture must lie in 0-100 %", path)
        else:
            _need(df, ["W1_g", "W2_g", "W3_g"], path)
            df = _numeric(df, ["W1_g", "W2_g", "W3_g"], path)
            w1, w2, w3 = (df[c].to_numpy() for c in ("W1_g", "W2_g", "W3_g"))
            _rule((w1 >= 0) & (w2 >= 0) & (w3 >= 0), "masses must not be negative", path)
            _rule(w2 > w1, "W2 (dish + wet sample) must exceed W1 (dish)", path)
            _rule((w3 >= w1) & (w3 <= w2), "W3 (dish + dried sample) must lie between W1 and W2", path)
            v = (w2 - w3) / (w2 - w1) * 100
        return [screen(v, "moisture_content", "%", rows)]
    if kind == "bulk_density":
        if "density_kg_m3" in df.columns:
            df = _numeric(df, ["density_kg_m3"], path)
            v = df["density_kg_m3"].to_numpy()
        else:
            vol_col = "V_m3" if "V_m3" in df.columns else "V_l"
            _need(df, ["m1_kg", "m2_kg", vol_col], path)
            df = _numeric(df, ["m1_kg", "m2_kg", vol_col], path)
            m1, m2, vol = df["m1_kg"].to_numpy(), df["m2_kg"].to_numpy(), df[vol_col].to_numpy()
            if vol_col == "V_l":
                vol = vol / 1000.0
            _rule((m1 >= 0) & (m2 >= 0), "masses must not be negative", path)
            _rule(m1 > m2, "m1 (full container) must exceed m2 (empty container)", path)
            _rule(vol > 0, "the container volume must be positive", path)
            v = (m1 - m2) / vol
        _rule(v > 0, "a bulk density must be positive", path)
        return [screen(v, "bulk_density", "kg/m3", rows)]
    if kind == "friction":
        _need(df, ["angle_deg"], path)
        df = _numeric(df, ["angle_deg"], path)
        a = df["angle_deg"].to_numpy()
        _rule((a > 0) & (a < 90), "tilt angles must lie strictly between 0 and 90 degrees", path)
        df["pair"] = df["pair"].astype(str).str.strip() if "pair" in df else "straw-straw"
        df["type"] = df["type"].astype(str).str.strip() if "type" in df else "static"
        _rule(df["pair"].isin(PAIRS).to_numpy(), f"pair must be one of {', '.join(PAIRS)}", path)
        _rule(df["type"].isin(("static", "rolling")).to_numpy(), "type must be static or rolling", path)
        out = []
        for (pair, typ), g in df.groupby(["pair", "type"], sort=True):
            mu = np.tan(np.radians(g["angle_deg"].to_numpy()))
            out.append(screen(mu, f"{typ}_friction_{pair.replace('-', '_')}", "", [i + 2 for i in g.index]))
        return out
    _need(df, ["H1_mm", "H2_mm"], path)
    df = _numeric(df, ["H1_mm", "H2_mm"], path)
    h1, h2 = df["H1_mm"].to_numpy(), df["H2_mm"].to_numpy()
    _rule((h1 > 0) & (h2 >= 0), "heights must be positive (H1 > 0, H2 >= 0)", path)
    _rule(h2 <= h1, "the rebound height H2 cannot exceed the drop height H1", path)
    df["pair"] = df["pair"].astype(str).str.strip() if "pair" in df else "straw-straw"
    _rule(df["pair"].isin(PAIRS).to_numpy(), f"pair must be one of {', '.join(PAIRS)}", path)
    out = []
    for pair, g in df.groupby("pair", sort=True):
        e = np.sqrt(g["H2_mm"].to_numpy() / g["H1_mm"].to_numpy())
        out.append(screen(e, f"restitution_{pair.replace('-', '_')}", "", [i + 2 for i in g.index]))
    return out


# quantity -> (config section, key) for --into
CONFIG_TARGETS = {
    "bulk_density": ("material.straw", "bulk_density_kg_m3"),
    "static_friction_straw_straw": ("parameters.static_friction_straw_straw", "default"),
    "static_friction_straw_steel": ("parameters.static_friction_straw_steel", "default"),
    "rolling_friction_straw_straw": ("parameters.rolling_friction_straw_straw", "default"),
    "rolling_friction_straw_steel": ("parameters.rolling_friction_straw_steel", "default"),
    "restitution_straw_straw": ("parameters.restitution_straw_straw", "default"),
    "restitution_straw_steel": ("parameters.restitution_straw_steel", "default"),
}


def set_toml_value(text: str, section: str, key: str, value: float) -> str:
    """Set ``key = value`` inside ``[section]`` of a TOML text, keeping everything else."""
    lines = text.splitlines(keepends=True)
    header = f"[{section}]"
    start = next((i for i, ln in enumerate(lines) if ln.strip().split("#")[0].strip() == header), None)
    rendered = f"{value:.6g}"
    if start is None:
        return text + ("" if text.endswith("\n") else "\n") + f"\n{header}\n{key} = {rendered}\n"
    end = next((i for i in range(start + 1, len(lines)) if lines[i].lstrip().startswith("[")), len(lines))
    for i in range(start + 1, end):
        stripped = lines[i].lstrip()
        if stripped.split("=")[0].strip() == key and "=" in stripped:
            comment = ""
            if "#" in lines[i]:
                comment = "  #" + lines[i].split("#", 1)[1].rstrip("\n")
            lines[i] = f"{key} = {rendered}{comment}\n"
            return "".join(lines)
    lines.insert(start + 1, f"{key} = {rendered}\n")
    return "".join(lines)


def values_for_config(summaries: list[Summary]) -> dict[tuple[str, str], float]:
    out = {}
    for s in summaries:
        if s.quantity in CONFIG_TARGETS and math.isfinite(s.mean):
            out[CONFIG_TARGETS[s.quantity]] = s.mean
    return out


def write_into_config(path: str | Path, summaries: list[Summary]) -> dict[tuple[str, str], float]:
    """Write the measured config values into the config file at ``path`` (other lines kept).

    The edited text must still load as a config (so a measured value outside its parameter's
    design range is refused with that rule's message, and nothing is written); the file is
    replaced atomically. Returns what was written.
    """
    from .config import load_config
    from .errors import ConfigError
    from .store import atomic_write_text

    target = Path(path)
    if not target.is_file():
        raise ConfigError(f"--into {path}: no such config file (a config may hold only what it "
                          "changes: create one with a [campaign] section, or copy the default with "
                          "`strawcal config > my.toml`)")
    try:
        text = target.read_text()
    except OSError as exc:
        raise ConfigError(f"--into {path}: cannot be read ({exc.strerror})") from None
    try:
        load_config(target)
    except ConfigError as exc:
        raise ConfigError(f"--into {path} is not a valid config as it stands, so nothing was written: "
                          f"{exc}") from None
    updates = values_for_config(summaries)
    if not updates:
        raise ConfigError("none of these measurements is a config value (moisture content is "
                          "reported only)")
    for (section, key), value in updates.items():
        text = set_toml_value(text, section, key, value)
    check = target.with_name(f".{target.name}.check.toml")
    try:
        check.write_text(text)
        try:
            load_config(check)
        except ConfigError as exc:
            raise ConfigError(f"--into {path}: the measured values would make an invalid config, so "
                              f"nothing was written: {str(exc).replace(str(check), str(target))}") from None
    except OSError as exc:
        raise ConfigError(f"--into {path}: its folder is not writable ({exc.strerror})") from None
    finally:
        check.unlink(missing_ok=True)
    try:
        atomic_write_text(target, text)
    except OSError as exc:
        raise ConfigError(f"--into {path}: cannot be written ({exc.strerror})") from None
    return updates
