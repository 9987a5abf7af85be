"""CSV and Parquet: the per-trial table (the device's own measures) and a trial's signals, units
in every header."""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from backend.reports.data import TrialRow, columns

#: CSV headers stay ASCII: a spreadsheet that guesses the file's encoding shows "N¬∑m" for N·m
ASCII_UNITS = str.maketrans({"·": ".", "²": "^2", "³": "^3", "°": "deg", "µ": "u"})


def header(name: str, unit: str) -> str:
    """``time [s]``, ``tau_aan_nm [N.m]``, ``mse_mm2 [mm^2]``: ASCII; a column without a unit
    keeps its bare name."""
    return f"{name} [{unit.translate(ASCII_UNITS)}]" if unit else name


#: the digits a CSV keeps beyond a measure's shown precision (".2f": 5 decimals): the
#: computation's float noise (2.297e-18, 46.37099999998263) goes, what a researcher needs stays
EXTRA_DECIMALS = 3


def _decimals(fmt: str) -> int | None:
    """The decimals a format spec shows (".2f" -> 2), or None for one that is not fixed-point."""
    if fmt.startswith(".") and fmt.endswith("f") and fmt[1:-1].isdigit():
        return int(fmt[1:-1])
    return None


def _cell(v: object, fmt: str = "") -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        shown = _decimals(fmt)
        if shown is None:
            return repr(v)  # round-trips exactly
        return repr(round(v, shown + EXTRA_DECIMALS) + 0.0)  # + 0.0: no "-0.0"
    return str(v)


def trials_csv(trials: Sequence[TrialRow], session_id: int, device: str) -> bytes:
    """One row per trial (or lap); ``session_id`` and ``trial_id`` first, then the measures of
    the device's result class by their API names, each header with its unit (``mae_mm [mm]``),
    each value to its declared precision and :data:`EXTRA_DECIMALS` more."""
    cols = columns(device)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["session_id", "trial_id", *(header(c.name, c.unit) for c in cols)])
    for t in trials:
        w.writerow([session_id, t.id, *(_cell(t.value(c.name), c.fmt) for c in cols)])
    return buf.getvalue().encode()


def signals_csv(cols: Mapping[str, NDArray[np.float64]], units: Mapping[str, str]) -> bytes:
    names = list(cols)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([f"{n} [{units.get(n, '').translate(ASCII_UNITS)}]" for n in names])
    if names:
        for row in zip(*(cols[n] for n in names), strict=True):
            w.writerow([repr(float(v)) for v in row])
    return buf.getvalue().encode()


def signals_parquet(cols: Mapping[str, NDArray[np.float64]], units: Mapping[str, str]) -> bytes:
    """Columns as float64; each column's unit in the schema metadata (``unit:q`` = ``rad``)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table({n: cols[n] for n in cols})
    table = table.replace_schema_metadata({f"unit:{n}": units.get(n, "") for n in cols})
    out = io.BytesIO()
    pq.write_table(table, out)
    return out.getvalue()
