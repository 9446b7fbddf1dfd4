"""Parameter dataclasses: SI inside, units in names at the edges, checked on creation.

Every component's parameters are a frozen dataclass deriving from :class:`Params`.
Each field is declared with :func:`quantity`, which records the unit used at the
edges (preset files, configs, CSV columns) and the accepted range::

    @dataclass(frozen=True)
    class Engine(Params):
        kind: ClassVar[str] = "engine"
        inertia: float = quantity("kgm2", gt=0, doc="rotor inertia")

Inside, ``Engine.inertia`` is in kg m^2; at the edges the key is ``inertia_kgm2``.
A field may hold a CasADi symbol instead of a number (a parameter that a fit or a
parametric MPC varies): ranges are checked on numbers only.
``Engine.from_edge({"inertia_kgm2": 0.003})`` converts and validates; a value out of
range raises ``ValueError`` naming the field, the value and the accepted range.

Beside its hard range (what the arithmetic accepts) every field has a plausible range
(what an aircraft of this class has), kept as data in ``hybriddesign/data/plausibility.toml``
keyed by ``kind.edge_name`` with a one-line rationale each. A number inside the hard range
but outside the plausible one is accepted with an :class:`ImplausibleValue` warning naming
the field, the value and the plausible range; the runner and ``evaluate`` carry these
warnings to the console and the report.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import tomllib
import warnings
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar, Iterator, Mapping

import numpy as np

from hybriddesign.models.ops import is_symbolic

PLAUSIBILITY_FILE = Path(__file__).resolve().parent.parent / "data" / "plausibility.toml"

# unit suffix -> (factor, offset) so that SI = value * factor + offset
UNITS: dict[str, tuple[float, float]] = {
    "": (1.0, 0.0),
    "1": (1.0, 0.0),
    "m": (1.0, 0.0),
    "mm": (1e-3, 0.0),
    "in": (0.0254, 0.0),
    "m2": (1.0, 0.0),
    "m3": (1.0, 0.0),
    "cm3": (1e-6, 0.0),
    "l": (1e-3, 0.0),
    "kg": (1.0, 0.0),
    "g": (1e-3, 0.0),
    "kgm2": (1.0, 0.0),
    "kg_per_m3": (1.0, 0.0),
    "kg_per_l": (1e3, 0.0),
    "kg_per_m2": (1.0, 0.0),
    "kg_per_kw": (1e-3, 0.0),
    "s": (1.0, 0.0),
    "ms": (1e-3, 0.0),
    "us": (1e-6, 0.0),
    "hz": (1.0, 0.0),
    "khz": (1e3, 0.0),
    "rad": (1.0, 0.0),
    "deg": (math.pi / 180.0, 0.0),
    "rad_per_s": (1.0, 0.0),
    "rad_per_s2": (1.0, 0.0),
    "m_per_s": (1.0, 0.0),
    "rpm": (math.pi / 30.0, 0.0),
    "rpm_per_v": (math.pi / 30.0, 0.0),
    "v": (1.0, 0.0),
    "mv": (1e-3, 0.0),
    "a": (1.0, 0.0),
    "ma": (1e-3, 0.0),
    "ohm": (1.0, 0.0),
    "mohm": (1e-3, 0.0),
    "h": (1.0, 0.0),
    "mh": (1e-3, 0.0),
    "uh": (1e-6, 0.0),
    "f": (1.0, 0.0),
    "mf": (1e-3, 0.0),
    "uf": (1e-6, 0.0),
    "w": (1.0, 0.0),
    "kw": (1e3, 0.0),
    "j": (1.0, 0.0),
    "wh": (3600.0, 0.0),
    "kwh": (3.6e6, 0.0),
    "c": (1.0, 0.0),
    "ah": (3600.0, 0.0),
    "mah": (3.6, 0.0),
    "n": (1.0, 0.0),
    "nm": (1.0, 0.0),
    "pa": (1.0, 0.0),
    "kpa": (1e3, 0.0),
    "k": (1.0, 0.0),
    "degc": (1.0, 273.15),
    "pct": (0.01, 0.0),
    "vs_per_rad": (1.0, 0.0),
    "nm_per_a": (1.0, 0.0),
    "n_per_rad2s2": (1.0, 0.0),
    "nm_per_rad2s2": (1.0, 0.0),
    "w_per_k": (1.0, 0.0),
    "j_per_kg": (1.0, 0.0),
    "wh_per_kg": (3600.0, 0.0),
    "kwh_per_kg": (3.6e6, 0.0),
    "mj_per_kg": (1e6, 0.0),
    "j_per_kgk": (1.0, 0.0),
    "kg_per_s": (1.0, 0.0),
    "kg_per_j": (1.0, 0.0),
    "g_per_kwh": (1e-3 / 3.6e6, 0.0),
    "m3_per_s": (1.0, 0.0),
    "ml_per_min": (1e-6 / 60.0, 0.0),
    "per_s": (1.0, 0.0),
    "n_s_per_m": (1.0, 0.0),
    "n_s2_per_m2": (1.0, 0.0),
    "nm_s_per_rad": (1.0, 0.0),
    "count": (1.0, 0.0),
}


def to_si(value: Any, unit: str) -> Any:
    """Convert an edge value (number, list or array) in ``unit`` to SI."""
    factor, offset = UNITS[unit]
    if isinstance(value, (list, tuple)):
        return tuple(float(v) * factor + offset for v in value)
    return value * factor + offset


def from_si(value: Any, unit: str) -> Any:
    """Convert an SI value back to ``unit`` for the edges."""
    factor, offset = UNITS[unit]
    if isinstance(value, (list, tuple)):
        return [(float(v) - offset) / factor for v in value]
    return (value - offset) / factor


def quantity(
    unit: str,
    default: Any = dataclasses.MISSING,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    monotone: str | None = None,
    integer: bool = False,
    doc: str = "",
) -> Any:
    """Declare a parameter field with its edge unit and accepted range.

    ``monotone`` ("increasing" or "decreasing", strictly) applies to tuple fields.
    Bounds are in SI units. A tuple default is stored as a tuple (immutable).
    """
    if unit not in UNITS:
        raise KeyError(f"unknown unit suffix {unit!r}")
    meta = dict(unit=unit, gt=gt, ge=ge, lt=lt, le=le, monotone=monotone, integer=integer, doc=doc)
    return field(default=default, metadata=meta)


def edge_name(f: dataclasses.Field) -> str:
    """Name of a field at the edges: ``inertia`` with unit ``kgm2`` -> ``inertia_kgm2``."""
    unit = f.metadata.get("unit", "")
    return f.name if unit in ("", "1", "count") else f"{f.name}_{unit}"


def _range_text(meta: Mapping[str, Any], unit: str) -> str:
    parts = []
    for key, sym in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
        if meta.get(key) is not None:
            parts.append(f"{sym} {from_si(meta[key], unit):g}")
    if meta.get("integer"):
        parts.append("an integer")
    return " and ".join(parts) if parts else "a finite number"


def _check_scalar(owner: str, name: str, value: Any, meta: Mapping[str, Any]) -> None:
    unit = meta.get("unit", "")
    shown = f"{owner}.{name}"
    expected = _range_text(meta, unit)
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{shown} = {value!r}: expected a number ({expected})") from None
    edge_v = from_si(v, unit)
    ok = math.isfinite(v)
    ok &= meta.get("gt") is None or v > meta["gt"]
    ok &= meta.get("ge") is None or v >= meta["ge"]
    ok &= meta.get("lt") is None or v < meta["lt"]
    ok &= meta.get("le") is None or v <= meta["le"]
    ok &= not meta.get("integer") or float(v).is_integer()
    if not ok:
        raise ValueError(f"{shown} = {edge_v:g}: expected {expected}")


def _check_field(owner: str, f: dataclasses.Field, value: Any) -> None:
    meta = f.metadata
    if "unit" not in meta or is_symbolic(value):
        return
    name = edge_name(f)
    if isinstance(value, tuple):
        if len(value) == 0:
            raise ValueError(f"{owner}.{name} is empty: expected at least one value")
        for i, v in enumerate(value):
            _check_scalar(owner, f"{name}[{i}]", v, meta)
        direction = meta.get("monotone")
        if direction:
            d = np.diff(np.asarray(value, dtype=float))
            bad = np.flatnonzero(d <= 0 if direction == "increasing" else d >= 0)
            if bad.size:
                i = int(bad[0])
                raise ValueError(
                    f"{owner}.{name} must be strictly {direction}: "
                    f"element {i + 1} ({from_si(value[i + 1], meta['unit']):g}) follows "
                    f"{from_si(value[i], meta['unit']):g}"
                )
    else:
        _check_scalar(owner, name, value, meta)


class ImplausibleValue(UserWarning):
    """A parameter inside its hard range but outside the range of real aircraft of this class."""


@contextlib.contextmanager
def implausible_values() -> Iterator[list[str]]:
    """Collect the :class:`ImplausibleValue` warnings raised inside, once each, in order.

    The list is filled when the block ends; other warnings pass through.
    """
    found: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ImplausibleValue)
        try:
            yield found
        finally:
            found.extend(dict.fromkeys(str(w.message) for w in caught if issubclass(w.category, ImplausibleValue)))
    for w in caught:
        if not issubclass(w.category, ImplausibleValue):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


@functools.cache
def plausible_ranges() -> dict[str, tuple[float, float, str]]:
    """``kind.edge_name`` -> (low, high, rationale), edge units, from :data:`PLAUSIBILITY_FILE`."""
    table = tomllib.loads(PLAUSIBILITY_FILE.read_text())
    return {f"{kind}.{name}": (float(r[0]), float(r[1]), str(r[2]))
            for kind, entries in table.items() for name, r in entries.items()}


def _check_plausible(owner: str, f: dataclasses.Field, value: Any) -> None:
    name = edge_name(f)
    bounds = plausible_ranges().get(f"{owner}.{name}")
    if bounds is None:
        return
    low, high, why = bounds
    for v in value if isinstance(value, tuple) else (value,):
        edge_v = from_si(float(v), f.metadata["unit"])
        if not low <= edge_v <= high:
            unit = f.metadata["unit"]
            shown = "" if unit in ("", "1", "count") else f" {unit}"
            warnings.warn(ImplausibleValue(f"{owner}.{name} = {edge_v:g}: outside the plausible range "
                                           f"{low:g}..{high:g}{shown} ({why})"), stacklevel=2)
            return


def check_quantities(obj: Any, owner: str) -> bool:
    """Validate every :func:`quantity` field of a dataclass instance; lists become tuples.

    Numbers are checked against their hard ranges (``ValueError``) and their plausible
    ranges (:class:`ImplausibleValue` warning); CasADi symbols (parameters exposed to an
    optimiser or a fit) pass unchecked. Returns True if every field is numeric, so that
    cross-field checks can run.
    """
    numeric = True
    for f in fields(obj):
        value = getattr(obj, f.name)
        if isinstance(value, list):
            value = tuple(value)
            object.__setattr__(obj, f.name, value)
        if is_symbolic(value):
            numeric = False
            continue
        _check_field(owner, f, value)
        if "unit" in f.metadata:
            _check_plausible(owner, f, value)
        if f.metadata.get("integer") and not isinstance(value, (int, tuple)):
            object.__setattr__(obj, f.name, int(value))
    return numeric


@dataclass(frozen=True)
class Params:
    """Base of all component parameter sets: frozen, SI, validated on creation.

    Subclasses set ``kind`` (the preset folder name) and may add cross-field checks
    in ``_check``. Subclasses with a ``kind`` are registered for preset loading.
    """

    kind: ClassVar[str] = ""
    label: ClassVar[str] = ""  # the name in messages and plausibility keys when there is no kind
    registry: ClassVar[dict[str, type["Params"]]] = {}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if cls.__dict__.get("kind"):
            Params.registry[cls.kind] = cls

    def __post_init__(self) -> None:
        if check_quantities(self, self.owner()):
            self._check()

    @classmethod
    def owner(cls) -> str:
        """The name in messages and plausibility keys: ``kind``, else ``label``, else the class name."""
        return cls.kind or cls.label or cls.__name__

    @property
    def is_symbolic(self) -> bool:
        """True if any field holds a CasADi symbol (a parameter exposed to an optimiser)."""
        return any(is_symbolic(getattr(self, f.name)) for f in fields(self))

    def _check(self) -> None:
        """Cross-field checks; raise ValueError naming the fields."""

    @classmethod
    def edge_fields(cls) -> dict[str, dataclasses.Field]:
        """Map edge names (``inertia_kgm2``) to dataclass fields."""
        return {edge_name(f): f for f in fields(cls) if f.init}

    @classmethod
    def from_edge(cls, values: Mapping[str, Any], base: "Params | None" = None) -> "Params":
        """Build from edge-unit keys, starting from ``base`` (or the defaults).

        Unknown keys raise ``KeyError`` with the accepted names; a value that is not a
        number (a boolean, text, a table; a list where the field is not a tuple) raises
        ``ValueError`` "owner.key = value: expected a number".
        """
        known = cls.edge_fields()
        kwargs: dict[str, Any] = {}
        for key, value in values.items():
            if key not in known:
                raise KeyError(unknown_key_message(cls.owner(), key, known))
            f = known[key]
            if "unit" in f.metadata:
                _check_type(f"{cls.owner()}.{key}", value, isinstance(f.default, tuple) or "tuple" in str(f.type))
            kwargs[f.name] = to_si(value, f.metadata["unit"]) if "unit" in f.metadata else value
        if base is not None:
            return dataclasses.replace(base, **kwargs)
        return cls(**kwargs)

    def to_edge(self) -> dict[str, Any]:
        """The parameters as edge-unit keys and plain Python values."""
        out: dict[str, Any] = {}
        for name, f in self.edge_fields().items():
            value = getattr(self, f.name)
            if "unit" in f.metadata:
                value = from_si(value, f.metadata["unit"])
                if f.metadata.get("integer"):
                    value = int(round(value))
            out[name] = value
        return out

    def replace(self, **changes: Any) -> "Params":
        """A copy with SI field values changed (validated again)."""
        return dataclasses.replace(self, **changes)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _check_type(shown: str, value: Any, sequence: bool) -> None:
    """Refuse a value that is no number (or, for a tuple field, no list of numbers)."""
    if is_symbolic(value) or _is_number(value):
        return
    if sequence and isinstance(value, (list, tuple, np.ndarray)) and all(_is_number(v) for v in value):
        return
    raise ValueError(f"{shown} = {value!r}: expected {'a list of numbers' if sequence else 'a number'}")


def unknown_key_message(owner: str, key: str, known: Mapping[str, Any]) -> str:
    """'engine has no parameter ... did you mean ...' with close matches."""
    import difflib

    close = difflib.get_close_matches(key, list(known), n=3, cutoff=0.5)
    hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
    return f"{owner} has no parameter {key!r}{hint} (accepted: {', '.join(sorted(known))})"
