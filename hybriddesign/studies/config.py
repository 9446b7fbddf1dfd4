"""Study configs: TOML files validated before anything runs.

A study config names a registered study kind, the hardware presets it uses,
parameter overrides and the kind's options; an optional ``[sweep]`` table varies
any of these over a grid or Monte Carlo samples::

    name = "quickstart"              # results go to results/<name>/<stamp>-<hash>/
    kind = "reproduce_damping_optimum"
    description = "What this study shows"
    seed = 0                         # seeds every random draw of the study

    [hardware]                       # role = "preset"  |  "kind/preset"  |  { preset = "...", <param>_<unit> = ... }
    engine = "zenoah-g320rc"

    [overrides]                      # dotted paths into hardware parameters, edge units in the key
    engine.inertia_kgm2 = 0.004

    [options]                        # the kind's own options (its pydantic model; unknown keys rejected)
    t_end_s = 2.0

    [sweep]                          # optional
    mode = "grid"                    # every combination; or "monte_carlo" with samples = N
    executor = "local"               # "local" (default), "process" (with jobs = N) or "dask" (scheduler = "tcp://...")
    "overrides.engine.inertia_kgm2" = [0.002, 0.004]        # grid: a list of values
    "options.t_end_s" = [1.0, 2.0]
    # monte_carlo: { uniform = [lo, hi] }, { loguniform = [lo, hi] }, { normal = [mean, std] },
    #              or a list of values drawn with equal probability

Roles not named in ``[hardware]`` use the kind's default preset. Sweep paths start
with ``options.``, ``overrides.``, ``hardware.`` or are ``seed``.

Every problem is reported as a :class:`ConfigError` naming the file, the key path
and the expected form, one line per problem.
"""

from __future__ import annotations

import copy
import difflib
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

import pydantic

from hybriddesign import presets
from hybriddesign.models.params import Params
from hybriddesign.studies.registry import Study, StudyKind, kind, kind_names, split_preset

if TYPE_CHECKING:
    from hybriddesign.studies.sweep import Sweep

class ConfigError(Exception):
    """A bad study config: ``file``, and one ``(key_path, message)`` per problem."""

    def __init__(self, file: str, key_path: str = "", message: str = "", problems: list[tuple[str, str]] | None = None):
        self.file = str(file)
        self.problems = list(problems) if problems else [(key_path, message)]
        super().__init__(str(self))

    @property
    def key_path(self) -> str:
        return self.problems[0][0]

    @property
    def message(self) -> str:
        return self.problems[0][1]

    def __str__(self) -> str:
        return "\n".join(f"{self.file}: {_printable(key) + ': ' if key else ''}{msg}" for key, msg in self.problems)


def _printable(text: str) -> str:
    """``text`` with control characters escaped (a key may hold any character; a message stays one line)."""
    return text if text.isprintable() else text.encode("unicode_escape").decode("ascii")


class _TopLevel(pydantic.BaseModel):
    """The fixed top-level keys of a study config."""

    model_config = pydantic.ConfigDict(extra="forbid", strict=True)

    name: str = pydantic.Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$", max_length=80)
    kind: str
    description: str = ""
    seed: int = pydantic.Field(0, ge=0, le=2**32 - 1)
    hardware: dict[str, Any] = {}
    overrides: dict[str, Any] = {}
    options: dict[str, Any] = {}
    sweep: dict[str, Any] | None = None


@dataclass(frozen=True)
class HardwareRef:
    """One hardware role: component kind, preset name and edge-unit overrides."""

    component: str
    preset: str
    overrides: Mapping[str, Any]
    inline: frozenset[str] = frozenset()  # override keys given in [hardware], not [overrides]

    def key_path(self, role: str, key: str) -> str:
        """Where the override ``key`` of ``role`` was written in the config."""
        return f"{'hardware' if key in self.inline else 'overrides'}.{role}.{key}"


@dataclass(frozen=True)
class StudyConfig:
    """A validated study config: the resolved :class:`Study` and what it came from."""

    file: str
    raw: Mapping[str, Any]
    study: Study
    spec: StudyKind = field(repr=False)
    hardware: Mapping[str, HardwareRef] = field(default_factory=dict)
    sweep: Sweep | None = None

    def resolved(self) -> dict[str, Any]:
        """The config with every default filled in, as plain TOML-able values.

        Hardware roles name their preset and carry every parameter value (the
        preset's figures and overrides exactly as given, other defaults in edge
        units), so the file records every figure the run used and re-runs it.
        """
        study = self.study
        hardware = {}
        for role, ref in self.hardware.items():
            values = {**study.hardware[role].to_edge(), **presets.read(ref.component, ref.preset).values, **ref.overrides}
            hardware[role] = {"preset": f"{ref.component}/{ref.preset}", **values}
        out: dict[str, Any] = {
            "name": study.name,
            "kind": study.kind,
            "description": study.description,
            "seed": study.seed,
            "hardware": hardware,
            "options": study.options.model_dump(mode="json"),
        }
        if self.sweep is not None:
            out["sweep"] = {**self.sweep.settings.model_dump(), **self.sweep.axes}
        return _drop_none(out)


def load(source: str | Path | Mapping[str, Any]) -> StudyConfig:
    """Read and validate a study config from a TOML file or a mapping.

    Raises :class:`ConfigError` for every kind of bad input.
    """
    if isinstance(source, Mapping):
        return build(source, "<mapping>")
    path = Path(source)
    return build(read_toml(path), str(source))


def loads(text: str, file: str = "<string>") -> StudyConfig:
    """Validate a study config given as TOML text."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(file, "", f"malformed TOML: {exc}") from None
    return build(data, file)


def read_toml(path: Path) -> dict[str, Any]:
    """The content of a TOML file, or a ConfigError naming the file."""
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(str(path), "", "file not found") from None
    except IsADirectoryError:
        raise ConfigError(str(path), "", "is a folder: expected a study .toml file") from None
    except OSError as exc:
        raise ConfigError(str(path), "", f"cannot read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ConfigError(str(path), "", "not UTF-8 text: expected a TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(path), "", f"malformed TOML: {exc}") from None


def build(data: Mapping[str, Any], file: str) -> StudyConfig:
    """Validate a parsed config (a mapping as TOML gives it) and resolve its study."""
    if not isinstance(data, Mapping):
        raise ConfigError(file, "", f"expected a table of keys, got {type(data).__name__}")
    _check_keys(data, file, "")
    top = validate_model(_TopLevel, data, file, "")
    spec = _kind(top.kind, file)
    if "design" in top.hardware and "design" in spec.options.model_fields:  # a design file (sizing.hardware) rides with the options
        top.options["design"] = top.hardware.pop("design")
    options = validate_model(spec.options, top.options, file, "options")
    hardware = _hardware_refs(top, spec, file)
    loaded = {role: _load_params(role, ref, file) for role, ref in hardware.items()}
    sweep = None
    if top.sweep is not None:
        from hybriddesign.studies.sweep import check_table  # the sweep module builds on this one

        sweep = check_table(top.sweep, spec, hardware, file)
    study = Study(top.name, top.kind, options, loaded, top.seed, top.description)
    return StudyConfig(file, copy.deepcopy(dict(data)), study, spec, hardware, sweep)


def set_path(data: Mapping[str, Any], path: str, value: Any) -> dict[str, Any]:
    """A copy of raw config ``data`` with the dotted ``path`` set to ``value``.

    ``hardware.<role>`` sets the role's preset (keeping inline parameters).
    """
    out = copy.deepcopy(dict(data))
    keys = path.split(".")
    if keys[0] == "hardware" and len(keys) == 2 and isinstance(out.get("hardware", {}).get(keys[1]), dict):
        keys.append("preset")
    node = out
    for key in keys[:-1]:
        child = node.get(key)
        if not isinstance(child, dict):
            child = node[key] = {}
        node = child
    node[keys[-1]] = value
    return out


# ---------------------------------------------------------------- validation helpers


def validate_model(model: type[pydantic.BaseModel], data: Any, file: str, prefix: str) -> Any:
    try:
        return model.model_validate(data)
    except pydantic.ValidationError as exc:
        problems = [_problem(model, err, prefix) for err in exc.errors(include_url=False)]
        raise ConfigError(file, problems=problems) from None


def _problem(model: type[pydantic.BaseModel], err: Mapping[str, Any], prefix: str) -> tuple[str, str]:
    """One pydantic error as (key path, message in the ConfigError form)."""
    loc = tuple(err.get("loc", ()))
    path = _join(prefix, loc)
    kind, ctx, value = err.get("type", ""), err.get("ctx") or {}, err.get("input")
    if kind == "extra_forbidden":
        return path, _unknown_key(str(loc[-1]), _fields_at(model, loc[:-1]))
    if kind == "missing":
        return path, "required key is missing"
    bounds = {"greater_than": "> {gt}", "greater_than_equal": ">= {ge}", "less_than": "< {lt}", "less_than_equal": "<= {le}"}
    if kind in bounds:
        bound = {k: f"{v:g}" if isinstance(v, float) else v for k, v in ctx.items()}
        return path, f"{show_value(value)} is out of range: expected {bounds[kind].format(**bound)}"
    if kind.endswith("_type") or kind.endswith("_parsing") or kind in ("model_attributes_type", "dict_type"):
        return path, f"{show_value(value)} has the wrong type: {_expected(kind, err)}"
    return path, f"{show_value(value)}: {err.get('msg', 'invalid value')}"


def _expected(kind: str, err: Mapping[str, Any]) -> str:
    names = {"dict_type": "a table", "model_type": "a table", "model_attributes_type": "a table",
             "string_type": "a string", "int_type": "an integer", "float_type": "a number",
             "bool_type": "true or false", "list_type": "a list", "tuple_type": "a list"}
    return f"expected {names[kind]}" if kind in names else str(err.get("msg", "")).lower()


def show_value(value: Any) -> str:
    """A value as messages quote it: strings in quotes, tables as "a table", at most 60 characters."""
    text = repr(value) if isinstance(value, str) else str(value)
    if isinstance(value, dict):
        text = "a table"
    return text if len(text) <= 60 else text[:57] + "..."


def _join(prefix: str, loc: tuple) -> str:
    path = prefix
    for part in loc:
        if isinstance(part, int):
            path += f"[{part}]"
        else:
            path = f"{path}.{part}" if path else str(part)
    return path


def _fields_at(model: type[pydantic.BaseModel], loc: tuple) -> list[str]:
    """Field names of the (nested) model found at ``loc``, for did-you-mean hints."""
    current: Any = model
    for part in loc:
        info = getattr(current, "model_fields", {}).get(part) if isinstance(part, str) else None
        if info is None:
            return []
        current = info.annotation
    return list(getattr(current, "model_fields", {})) if isinstance(current, type) else []


def _unknown_key(key: str, known: list[str]) -> str:
    return "unknown key" + did_you_mean(key, known)


def did_you_mean(key: str, known: list[str], accepted: bool = True) -> str:
    """'; did you mean 'x'? (accepted: ...)' for a key not among ``known``."""
    close = difflib.get_close_matches(key, known, n=3, cutoff=0.5)
    hint = f"; did you mean {', '.join(map(repr, close))}?" if close else ""
    return hint + (f" (accepted: {', '.join(sorted(known))})" if known and accepted else "")


def _kind(name: str, file: str) -> StudyKind:
    spec = kind(name)
    if spec is None:
        known = kind_names()
        raise ConfigError(file, "kind", f"unknown study kind {name!r}{did_you_mean(name, known)}"
                          + ("" if known else " (no kinds registered)"))
    return spec


def _hardware_refs(top: _TopLevel, spec: StudyKind, file: str) -> dict[str, HardwareRef]:
    """Each role's component kind, preset and overrides (inline, then [overrides])."""
    problems: list[tuple[str, str]] = []
    for section in ("hardware", "overrides"):
        for role in getattr(top, section):
            if role not in spec.hardware:
                problems.append((f"{section}.{role}", f"study kind {spec.name!r} has no hardware role {role!r}"
                                 + did_you_mean(role, list(spec.hardware))))
    refs = {}
    for role, default in spec.hardware.items():
        component, preset = split_preset(default)
        entry = top.hardware.get(role, preset)
        inline: dict[str, Any] = {}
        if isinstance(entry, dict):
            inline = {k: v for k, v in entry.items() if k != "preset"}
            entry = entry.get("preset", preset)
        extra = top.overrides.get(role, {})
        if not isinstance(entry, str) or not entry:
            problems.append((f"hardware.{role}", f"{show_value(entry)} has the wrong type: expected a preset name such as {preset!r}"))
            continue
        if not isinstance(extra, dict):
            problems.append((f"overrides.{role}", f"{show_value(extra)} has the wrong type: expected a table of <param>_<unit> = value"))
            continue
        if "/" in entry:
            named, _, entry = entry.partition("/")
            if named != component:
                problems.append((f"hardware.{role}", f"{named + '/' + entry!r}: expected a {component} preset for role {role!r}"))
                continue
        refs[role] = HardwareRef(component, entry, {**inline, **extra}, frozenset(set(inline) - set(extra)))
    if problems:
        raise ConfigError(file, problems=problems)
    return refs


def _load_params(role: str, ref: HardwareRef, file: str) -> Params:
    """Load a preset with its overrides; parameter errors name the key path."""
    try:
        presets.read(ref.component, ref.preset)
    except (KeyError, ValueError) as exc:
        raise ConfigError(file, f"hardware.{role}", _text(exc)) from None
    cls = Params.registry[ref.component]
    known = cls.edge_fields()
    for key, value in ref.overrides.items():
        if key not in known:
            raise ConfigError(file, ref.key_path(role, key), _unknown_key(key, list(known)))
        listed = isinstance(known[key].default, tuple) or str(known[key].type).startswith("tuple")
        if "unit" in known[key].metadata and not _numeric(value, listed):
            raise ConfigError(file, ref.key_path(role, key), f"{show_value(value)} has the wrong type: expected "
                              + ("a list of numbers" if listed else "a number"))
    try:
        return presets.load(ref.component, ref.preset, ref.overrides)
    except (KeyError, ValueError, TypeError, ArithmeticError) as exc:
        message = _text(exc)
        named = [k for k in ref.overrides if f"{ref.component}.{k}" in message]
        path = ref.key_path(role, named[0]) if named else f"hardware.{role}"
        raise ConfigError(file, path, message) from None


def _numeric(value: Any, listed: bool = False) -> bool:
    """A number (not a boolean), or with ``listed`` a list of numbers."""
    if listed:
        return isinstance(value, list) and all(_numeric(v) for v in value)
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _check_keys(data: Mapping[Any, Any], file: str, prefix: str) -> None:
    """Every key of a (nested) mapping must be a string, as in TOML."""
    for key, value in data.items():
        if not isinstance(key, str):
            raise ConfigError(file, prefix, f"key {key!r} has the wrong type: expected a string")
        if isinstance(value, Mapping):
            _check_keys(value, file, f"{prefix}.{key}" if prefix else key)


def _text(exc: BaseException) -> str:
    return str(exc.args[0]) if exc.args else type(exc).__name__


def _drop_none(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _drop_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_drop_none(v) for v in value if v is not None]
    return value
