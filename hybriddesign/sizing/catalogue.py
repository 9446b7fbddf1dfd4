"""Component catalogue: validated tables of real parts.

The tables live as CSV files in ``hybriddesign/data/catalogue/`` (one row per product,
SI-suffixed columns, a ``source`` and a ``reliability`` grade per row; see the README
there). ``load_catalogue`` reads them, appends user rows (the study-config route) and
checks every row against ``SCHEMA``, the one description of columns, types and ranges.
No physics here: derived figures are computed once, offline, and marked in ``derived``.
"""

from __future__ import annotations

import difflib
import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, NamedTuple

import pandas as pd

DATA_DIR = Path(__file__).resolve().parent.parent / "data" / "catalogue"
GRADES = ("A", "B", "C", "D")


class CatalogueError(ValueError):
    """A catalogue table or row that breaks the schema (message names file, row, column).

    ``problems`` lists every problem found, one line each; the message shows the first 30.
    """

    def __init__(self, message: str, problems: list[str] | None = None):
        super().__init__(message)
        self.problems = problems if problems is not None else [message]


class Col(NamedTuple):
    """Schema of one column: type, inclusive range, whether a figure is required.

    ``lo_open`` makes the lower bound exclusive (``> lo``), for strictly positive figures.
    ``choices`` restricts a text column to the listed values.
    """

    dtype: str  # "float", "int" or "str"
    lo: float | None = None
    hi: float | None = None
    required: bool = True
    lo_open: bool = False
    choices: tuple[str, ...] | None = None


def _pos(hi: float, required: bool = True) -> Col:
    return Col("float", 0.0, hi, required, lo_open=True)


_TEXT = Col("str")
_OPT_TEXT = Col("str", required=False)
_PRICE = Col("float", 0.0, None, required=False, lo_open=True)  # USD per product (fuels: not a product)
_COMMON = {
    "derived": _OPT_TEXT,
    "source": _TEXT,
    "reliability": Col("str", choices=GRADES),
    "notes": _OPT_TEXT,
}
_THROTTLE = ("50", "75", "100")

SCHEMA: dict[str, dict[str, Col]] = {
    "engines": {
        "name": _TEXT,
        "cycle": Col("str", choices=("two_stroke", "four_stroke")),
        "displacement_cm3": _pos(1000.0),
        "max_power_w": _pos(1e5),
        "max_power_speed_rpm": _pos(20000.0, required=False),
        "max_torque_nm": _pos(200.0, required=False),
        "idle_speed_rpm": _pos(10000.0, required=False),
        "mass_kg": _pos(100.0),
        "bsfc_g_per_kwh": Col("float", 150.0, 2000.0),
        "price_usd": _PRICE,
        **_COMMON,
    },
    "generators": {
        "name": _TEXT,
        "kv_rpm_per_v": _pos(2000.0),
        "max_current_a": _pos(1000.0),
        "continuous_current_a": _pos(1000.0, required=False),
        "max_power_w": _pos(1e5),
        "mass_kg": _pos(50.0),
        "resistance_ohm": _pos(10.0),
        "no_load_current_a": _pos(50.0),
        "inductance_h": _pos(1.0, required=False),
        "pole_pairs": Col("int", 1, 100, required=False),
        "max_cells": Col("int", 1, 30, required=False),
        "price_usd": _PRICE,
        **_COMMON,
    },
    "batteries": {
        "name": _TEXT,
        "chemistry": _TEXT,
        "cells_series": Col("int", 1, 30),
        "cells_parallel": Col("int", 1, 100),
        "capacity_mah": _pos(1e6),
        "c_rating": _pos(500.0),
        "mass_kg": _pos(100.0),
        "energy_wh": _pos(1e5),
        "price_usd": _PRICE,
        **_COMMON,
    },
    "propulsors": {
        "name": _TEXT,
        "motor": _TEXT,
        "propeller": _TEXT,
        "prop_diameter_in": Col("float", 17.0, 35.5),
        "blades": Col("int", 2, 8, required=False),
        "kv_rpm_per_v": _pos(2000.0, required=False),
        "voltage_v": _pos(200.0),
        **{
            f"{kind}_{pct}pct_{unit}": _pos(hi)
            for pct in _THROTTLE
            for kind, unit, hi in (("input_power", "w", 1e5), ("thrust", "n", 1e4))
        },
        "motor_mass_kg": _pos(20.0, required=False),
        "mass_kg": _pos(20.0),
        "max_current_a": _pos(1000.0),
        "price_usd": _PRICE,
        **_COMMON,
    },
    "converters": {
        "name": _TEXT,
        "topology": _TEXT,
        "input_voltage_min_v": _pos(1000.0),
        "input_voltage_max_v": _pos(1000.0),
        "output_voltage_min_v": _pos(1000.0),
        "output_voltage_max_v": _pos(1000.0),
        "max_power_w": _pos(1e5),
        "max_output_current_a": _pos(1000.0),
        "max_input_current_a": _pos(1000.0, required=False),
        "efficiency": Col("float", 0.0, 1.0, lo_open=True),
        "efficiency_min": Col("float", 0.0, 1.0, required=False, lo_open=True),
        "mass_kg": _pos(50.0),
        "switching_frequency_hz": _pos(1e8, required=False),
        "output_inductance_h": _pos(1.0, required=False),
        "output_capacitance_f": _pos(10.0, required=False),
        "price_usd": _PRICE,
        **_COMMON,
    },
    "frames": {
        "name": _TEXT,
        "rotors": Col("int", 3, 16),
        "wheelbase_m": _pos(10.0),
        "max_prop_diameter_in": _pos(100.0),
        "mass_kg": _pos(200.0),
        "price_usd": _PRICE,
        **_COMMON,
    },
    "avionics": {
        "name": _TEXT,
        "category": _TEXT,
        "mass_kg": _pos(10.0),
        "power_w": Col("float", 0.0, 1000.0, required=False),
        "price_usd": _PRICE,
        **_COMMON,
    },
    "fuels": {
        "name": _TEXT,
        "lower_heating_value_j_per_kg": _pos(1.5e8),
        "density_kg_per_m3": _pos(2000.0),
        "oil_ratio": _pos(1000.0, required=False),
        **_COMMON,
    },
}

# Columns whose values must increase along the row: (columns, strictly).
ORDERED: dict[str, list[tuple[tuple[str, ...], bool]]] = {
    "engines": [(("idle_speed_rpm", "max_power_speed_rpm"), True)],
    "generators": [(("continuous_current_a", "max_current_a"), False)],
    "propulsors": [
        (tuple(f"input_power_{p}pct_w" for p in _THROTTLE), True),
        (tuple(f"thrust_{p}pct_n" for p in _THROTTLE), True),
        (("motor_mass_kg", "mass_kg"), False),
    ],
    "converters": [
        (("input_voltage_min_v", "input_voltage_max_v"), False),
        (("output_voltage_min_v", "output_voltage_max_v"), False),
        (("efficiency_min", "efficiency"), False),
    ],
}


@dataclass(frozen=True)
class Catalogue:
    """Validated component tables, one DataFrame per table name (columns as in ``SCHEMA``)."""

    tables: dict[str, pd.DataFrame]

    def table(self, name: str) -> pd.DataFrame:
        """The table ``name``; unknown names raise KeyError with the closest table names."""
        if name not in self.tables:
            raise KeyError(_unknown("table", name, list(self.tables)))
        return self.tables[name]

    def names(self, table: str) -> list[str]:
        """Product names in ``table``, in file order."""
        return self.table(table)["name"].tolist()

    def get(self, table: str, name: str) -> pd.Series:
        """The row of product ``name`` in ``table``; unknown names (or not text) raise KeyError with close matches."""
        rows = self.table(table)
        if not isinstance(name, str):
            raise KeyError(f"{table} entry {name!r}: expected a name (text); see hybriddesign catalogue {table}")
        hit = rows[rows["name"] == name]
        if hit.empty:
            raise KeyError(_unknown(f"{table} entry", name, rows["name"].tolist()))
        return hit.iloc[0]

    def describe(self) -> pd.DataFrame:
        """Row count, reliability histogram and number of rows with derived figures, per table."""
        lines = []
        for name, df in self.tables.items():
            counts = df["reliability"].value_counts()
            lines.append(
                {
                    "table": name,
                    "rows": len(df),
                    **{g: int(counts.get(g, 0)) for g in GRADES},
                    "with_derived": int((df["derived"] != "").sum()),
                }
            )
        return pd.DataFrame(lines).set_index("table")


def load_catalogue(
    extra: Mapping[str, str | Path | pd.DataFrame] | None = None,
    directory: str | Path = DATA_DIR,
) -> Catalogue:
    """Read and validate the catalogue tables, with optional user rows appended.

    Parameters
    ----------
    extra : mapping of table name to a CSV path or a DataFrame, optional
        Rows appended to that table (the study-config route), validated like the shipped
        rows; a name already in the table is a duplicate error.
    directory : path, optional
        Folder holding ``<table>.csv`` for every table in ``SCHEMA`` (default: the
        package's own catalogue).

    Raises
    ------
    CatalogueError
        Listing every problem with its file, 1-based data row (and product name),
        column and the expected range.
    """
    extra = dict(extra or {})
    unknown = sorted(set(extra) - set(SCHEMA))
    if unknown:
        raise CatalogueError(_unknown("catalogue table", unknown[0], list(SCHEMA)))
    tables, problems = {}, []
    for name, schema in SCHEMA.items():
        shipped, found = _read_checked(Path(directory) / f"{name}.csv", name)
        parts = [shipped]
        if name in extra:
            parts.append(_read(extra[name], label=f"extra rows for table '{name}'"))
            found = found + _check_frame(*parts[1], name)
        found = found or _duplicates(parts)
        if not found:
            tables[name] = _combine(parts, schema)
        problems += found
    if problems:
        shown = "\n  ".join(problems[:30])
        more = f"\n  ... and {len(problems) - 30} more" if len(problems) > 30 else ""
        raise CatalogueError(f"catalogue has {len(problems)} problem(s):\n  {shown}{more}", problems)
    return Catalogue(tables)


def _read_checked(path: Path, table: str) -> tuple[tuple[pd.DataFrame, str], list[str]]:
    """A catalogue file read and checked, cached while the file is unchanged."""
    if not path.is_file():
        raise CatalogueError(f"{path}: catalogue file not found")
    return _read_checked_cached(str(path), path.stat().st_mtime_ns, table)


@functools.lru_cache(maxsize=64)
def _read_checked_cached(path: str, mtime_ns: int, table: str) -> tuple[tuple[pd.DataFrame, str], list[str]]:
    part = _read(path)
    return part, _check_frame(*part, table)


def _read(src: str | Path | pd.DataFrame, label: str | None = None) -> tuple[pd.DataFrame, str]:
    """A table as text cells ('' for empty) and the label used in messages."""
    if isinstance(src, pd.DataFrame):
        df = src.astype(object).where(src.notna(), "").astype(str)
        origin = label or "DataFrame"
    else:
        origin = str(src)
        if not Path(src).is_file():
            raise CatalogueError(f"{origin}: catalogue file not found")
        df = pd.read_csv(src, dtype=str, keep_default_na=False)
    return df.apply(lambda column: column.str.strip()), origin


def _check_frame(df: pd.DataFrame, origin: str, table: str) -> list[str]:
    """Column-level and cell-level problems of one source of rows."""
    schema = SCHEMA[table]
    missing = [c for c, col in schema.items() if col.required and c not in df.columns]
    if missing:
        return [f"{origin}: missing required column(s) {missing}"]
    extra_cols = [c for c in df.columns if c not in schema]
    if extra_cols:
        return [f"{origin}: unknown column(s) {extra_cols}; expected columns: {list(schema)}"]
    problems = []
    for i, row in enumerate(df.to_dict("records"), start=1):
        where = f"{origin}: row {i} ({row.get('name') or 'no name'!r})"
        for c, col in schema.items():
            msg = _check_cell(row.get(c, ""), col)
            if msg:
                problems.append(f"{where}, column '{c}': {msg}")
        problems += _check_order(row, table, where)
    return problems


def _check_cell(text: str, col: Col) -> str | None:
    """Why a cell breaks its column schema, or None."""
    if text == "":
        return "missing required figure" if col.required else None
    if col.dtype == "str":
        if col.choices and text not in col.choices:
            return f"{text!r} is not one of {list(col.choices)}"
        return None
    try:
        value = float(text)
    except ValueError:
        return f"{text!r} is not a number; expected {_range(col)}"
    if col.dtype == "int" and not value.is_integer():
        return f"{text} is not an integer; expected {_range(col)}"
    below = col.lo is not None and (value <= col.lo if col.lo_open else value < col.lo)
    above = col.hi is not None and value > col.hi
    if below or above or not math.isfinite(value):
        return f"{text} is out of range; expected {_range(col)}"
    return None


def _check_order(row: dict, table: str, where: str) -> list[str]:
    """Problems with columns that must increase along the row (throttle points, ranges)."""
    problems = []
    for cols, strict in ORDERED.get(table, []):
        values = [(c, _number(row.get(c, ""))) for c in cols]
        values = [(c, v) for c, v in values if v is not None]
        for (c0, v0), (c1, v1) in zip(values, values[1:]):
            if v1 < v0 or (strict and v1 == v0):
                relation = "greater than" if strict else "at least"
                problems.append(f"{where}, column '{c1}': {v1:g} must be {relation} '{c0}' = {v0:g}")
    return problems


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def _duplicates(parts: list[tuple[pd.DataFrame, str]]) -> list[str]:
    """Names that occur twice, within a source or across sources."""
    seen: dict[str, str] = {}
    problems = []
    for df, origin in parts:
        for i, name in enumerate(df["name"], start=1):
            if name in seen:
                problems.append(f"{origin}: row {i} ({name!r}), column 'name': duplicate name (also {seen[name]})")
            seen.setdefault(name, f"{origin} row {i}")
    return problems


def _combine(parts: list[tuple[pd.DataFrame, str]], schema: dict[str, Col]) -> pd.DataFrame:
    """Concatenate validated sources and type the columns."""
    frame = pd.concat([df.reindex(columns=list(schema), fill_value="") for df, _ in parts], ignore_index=True)
    for c, col in schema.items():
        if col.dtype == "str":
            frame[c] = frame[c].astype(str)
        else:
            values = pd.to_numeric(frame[c], errors="coerce")  # cells are validated: only '' fails
            frame[c] = values.astype("Int64") if col.dtype == "int" else values.astype(float)
    return frame


def _range(col: Col) -> str:
    lo = "-inf" if col.lo is None else f"{col.lo:g}"
    hi = "inf" if col.hi is None else f"{col.hi:g}"
    kind = "integer" if col.dtype == "int" else "number"
    return f"{kind} in {'(' if col.lo_open else '['}{lo}, {hi}]"


def _unknown(what: str, name: str, known: list[str]) -> str:
    close = difflib.get_close_matches(name, known, n=3, cutoff=0.3)
    hint = f"closest matches: {close}" if close else f"known: {known[:10]}"
    return f"unknown {what} {name!r}; {hint}"
