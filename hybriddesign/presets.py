"""Hardware presets: parameter sets of real parts, stored as TOML with a source per figure.

A preset file lives at ``hybriddesign/data/presets/<kind>/<name>.toml``::

    description = "Maytech MTO6374-170-HA-C outrunner (thesis generator)"
    [values]                      # edge units in the key names
    kv_rpm_per_v = 169.8
    [sources]                     # one entry per value: where the figure comes from
    kv_rpm_per_v = "thesis table 4.2, measured"

``load("generator", "maytech-mto6374-170")`` returns the validated parameter
dataclass registered for that kind (see :class:`hybriddesign.models.params.Params`).
The kinds are those of the modules in :data:`PARAMS_MODULES`, imported on first use.
"""

from __future__ import annotations

import difflib
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping

import hybriddesign.models
from hybriddesign.models.params import Params

PRESET_DIR = Path(__file__).parent / "data" / "presets"
#: modules beyond ``hybriddesign.models.*`` that define parameter classes with a preset kind
PARAMS_MODULES = ("hybriddesign.powertrain.rigs",)


@dataclass(frozen=True)
class PresetFile:
    """The raw content of one preset file."""

    kind: str
    name: str
    path: Path
    description: str
    values: Mapping[str, Any]
    sources: Mapping[str, str]


def kinds() -> list[str]:
    """Component kinds that have a parameter class."""
    _import_params_modules()
    return sorted(Params.registry)


def names(kind: str | None = None) -> dict[str, list[str]]:
    """Preset names per kind (only ``kind`` if given)."""
    found = {k: sorted(p.stem for p in (PRESET_DIR / k).glob("*.toml")) for k in kinds()}
    if kind is not None:
        _check_kind(kind)
        return {kind: found[kind]}
    return {k: v for k, v in found.items() if v}


@lru_cache(maxsize=None)
def read(kind: str, name: str) -> PresetFile:
    """Read and check the structure of one preset file (not yet the physics)."""
    _check_kind(kind)
    path = PRESET_DIR / kind / f"{name}.toml"
    if not path.is_file():
        available = names(kind)[kind]
        close = difflib.get_close_matches(name, available, n=3, cutoff=0.4)
        hint = f"; did you mean {', '.join(map(repr, close))}?" if close else ""
        raise KeyError(f"no {kind} preset {name!r}{hint} (available: {', '.join(available) or 'none'})")
    with path.open("rb") as fh:
        try:
            data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path}: malformed TOML: {exc}") from None
    values = data.get("values", {})
    sources = data.get("sources", {})
    unsourced = sorted(set(values) - set(sources))
    if unsourced:
        raise ValueError(f"{path}: values without a source: {', '.join(unsourced)}")
    return PresetFile(kind, name, path, data.get("description", ""), values, sources)


def load(kind: str, name: str, overrides: Mapping[str, Any] | None = None) -> Params:
    """The validated parameter set of a preset, with optional edge-unit overrides."""
    preset = read(kind, name)
    cls = Params.registry[kind]  # read() checked the kind, importing every parameter module
    merged = {**preset.values, **(overrides or {})}
    try:
        return cls.from_edge(merged)
    except (KeyError, ValueError, TypeError) as exc:
        msg = exc.args[0] if exc.args else str(exc)
        raise type(exc)(f"preset {kind}/{name} ({preset.path.name}): {msg}") from None


def _check_kind(kind: str) -> None:
    known = kinds()
    if kind not in known:
        close = difflib.get_close_matches(kind, known, n=3, cutoff=0.5)
        hint = f"; did you mean {', '.join(map(repr, close))}?" if close else ""
        raise KeyError(f"unknown component kind {kind!r}{hint} (known: {', '.join(known)})")


def _import_params_modules() -> None:
    """Import every module of ``hybriddesign.models`` and :data:`PARAMS_MODULES` so that all kinds register."""
    import importlib
    import pkgutil

    for info in pkgutil.iter_modules(hybriddesign.models.__path__):
        importlib.import_module(f"hybriddesign.models.{info.name}")
    for module in PARAMS_MODULES:
        importlib.import_module(module)
