"""Reading the CSV tables users hand in (responses, bench measurements, prediction points).

pandas reads a header that names a column twice by renaming the second (``angle`` becomes
``angle.1``), so a table with a repeated column was refused for a column its author never
wrote, or read with one of the two silently unused. Here a repeated name is an error that
names it; so is a file that is no readable CSV.
"""

from __future__ import annotations

import csv
from collections import Counter
from pathlib import Path

import pandas as pd

from .errors import InputError


def read_table(path: str | Path, label: str | None = None, **read_csv_kwargs) -> pd.DataFrame:
    """``pandas.read_csv(path)``, refusing an unreadable file or a repeated column name with an
    InputError that starts with ``label`` (default: the path, quoted).

    >>> import tempfile, os
    >>> with tempfile.NamedTemporaryFile("w", suffix=".csv", delete=False) as fh:
    ...     _ = fh.write("C,angle, angle\\n0.1,40,41\\n")
    >>> read_table(fh.name, "t.csv")
    Traceback (most recent call last):
    ...
    strawcal.errors.InputError: t.csv: column 'angle' is given twice (columns 2 and 3); keep one of them
    >>> os.unlink(fh.name)
    """
    p = Path(path)
    label = label or repr(str(p))
    try:
        with p.open(newline="") as fh:
            header = next((row for row in csv.reader(fh) if any(cell.strip() for cell in row)), [])
        table = pd.read_csv(p, **read_csv_kwargs)
    except (OSError, UnicodeDecodeError, csv.Error, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise InputError(f"{label} is not a readable CSV: {exc}") from None
    names = [cell.strip() for cell in header]
    for name, k in Counter(names).items():
        if k > 1 and name:
            where = [str(i + 1) for i, n in enumerate(names) if n == name]
            times = "twice" if k == 2 else f"{k} times"
            raise InputError(f"{label}: column {name!r} is given {times} (columns {', '.join(where[:-1])} and "
                             f"{where[-1]}); keep one of them")
    return table
