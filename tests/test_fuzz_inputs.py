"""Property tests: random values, types and structures in every config and design field.

Every outcome must be a result or a one-line error per problem, each naming the
input file, with exit 2 for bad input: never a crash or a traceback. Validation
paths only (no study runs): 1800 examples here, with test_config's and
test_evaluate's fuzzers about 2200.
"""

from __future__ import annotations

import contextlib
import copy
import io
import tomllib

import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings, strategies as st

from hybriddesign.cli import main
from hybriddesign.models.params import Params
from hybriddesign.sizing.catalogue import load_catalogue
from hybriddesign.sizing.evaluate import SizingOptions
from hybriddesign.sizing.headline import CATALOGUE_KEYS, DesignError, HeadlineDesign, evaluate_design, read_design
from hybriddesign.studies import config as cfg
from hybriddesign.studies.registry import kinds
from hybriddesign.studies.sweep import DISTRIBUTIONS, SWEEP_SETTINGS

from conftest import REPO_ROOT

FAST = ("quickstart", "reproduce_buck_cascade", "reproduce_dc_bus_pid", "reproduce_load_sharing",
        "reproduce_power_unit_tests", "reproduce_sizing_table32", "sizing_hexa_endurance")  # validate in < 10 ms
STUDIES = {name: tomllib.loads((REPO_ROOT / "studies" / f"{name}.toml").read_text()) for name in FAST}
DESIGNS = {p.stem: read_design(p) for p in sorted((REPO_ROOT / "examples" / "designs").glob("*.toml"))}


def fuzz(examples: int) -> settings:
    """Deterministic (derandomized) examples, no deadline: CI gets the same inputs every run."""
    return settings(max_examples=examples, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


scalars = (st.booleans() | st.integers() | st.integers(-3, 50) | st.floats() | st.floats(-10, 1e4)
           | st.text(max_size=12) | st.dates())
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=3),
                      max_leaves=6)


def fields_of(raw: dict) -> list[tuple[str, ...]]:
    """Every key path a config of this kind accepts: top level, options, hardware roles and parameters."""
    spec = kinds()[raw["kind"]]
    paths = [(k,) for k in ("name", "kind", "description", "seed", "hardware", "overrides", "options", "sweep")]
    paths += [("options", name) for name in spec.options.model_fields]
    for role, default in spec.hardware.items():
        paths += [("hardware", role), ("hardware", role, "preset")]
        paths += [(section, role, key) for key in Params.registry[default.partition("/")[0]].edge_fields()
                  for section in ("overrides", "hardware")]
    return paths


def put(raw: dict, path: tuple[str, ...], value) -> dict:
    """A copy of ``raw`` with ``value`` at ``path`` (tables on the way created or replaced)."""
    out = copy.deepcopy(raw)
    node = out
    for key in path[:-1]:
        if not isinstance(node.get(key), dict):
            node[key] = {}
        node = node[key]
    node[path[-1]] = value
    return out


def check_cli(argv: list[str], file) -> tuple[int, str]:
    """Run the CLI in-process; assert exit 0/2 (3: an infeasible design) and that every stderr line names ``file``."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    lines = err.getvalue().split("\n")[:-1]  # only newlines end lines (splitlines also splits at \x1e...)
    assert code in (0, 2, 3), err.getvalue()
    assert "Traceback" not in err.getvalue() and "internal error" not in err.getvalue(), err.getvalue()
    assert all(line.startswith(f"{file}: ") for line in lines), err.getvalue()
    assert (code == 2) == any(": warning: " not in line for line in lines), err.getvalue()
    return code, err.getvalue()


def validate(tmp_path, raw: dict) -> tuple[int, str]:
    path = tmp_path / "fuzz.toml"
    try:
        path.write_text(tomli_w.dumps(raw))
    except (TypeError, ValueError):  # not expressible in TOML (e.g. a key of the wrong type): nothing to test
        return 0, ""
    return check_cli(["validate", str(path)], path)


@fuzz(700)
@given(data=st.data(), name=st.sampled_from(FAST), value=values)
def test_any_value_in_any_study_field_validates_or_is_one_line_per_problem(tmp_path, data, name, value):
    raw = STUDIES[name]
    path = data.draw(st.sampled_from(fields_of(raw)))
    validate(tmp_path, put(raw, path, value))


@fuzz(200)
@given(data=st.data(), name=st.sampled_from(FAST), extra=st.dictionaries(st.text(max_size=10), values, max_size=3))
def test_unknown_keys_and_whole_tables_validate_or_are_named(tmp_path, data, name, extra):
    raw = STUDIES[name]
    section = data.draw(st.sampled_from(["", "options", "overrides", "hardware"]))
    changed = {**raw, **extra} if not section else {**raw, section: {**raw.get(section, {}), **extra}}
    validate(tmp_path, changed)


@fuzz(250)
@given(data=st.data(), mode=st.sampled_from(["grid", "monte_carlo"]), settings_=st.dictionaries(
    st.sampled_from(SWEEP_SETTINGS), values | st.integers(1, 4), max_size=2))
def test_any_sweep_table_validates_every_point_or_is_named(tmp_path, data, mode, settings_):
    raw = STUDIES["quickstart"]
    paths = ["options." + k for k in kinds()[raw["kind"]].options.model_fields] + ["seed", "options.nope", "x.y"]
    distribution = st.dictionaries(st.sampled_from(DISTRIBUTIONS), st.lists(st.floats(-1, 3), max_size=3),
                                   min_size=1, max_size=1)
    axis_values = st.lists(values | st.floats(0.1, 2.0), max_size=3) | values | distribution
    axes = data.draw(st.dictionaries(st.sampled_from(paths), axis_values, min_size=1, max_size=2))
    sweep = {"mode": mode, **({"samples": 3} if mode == "monte_carlo" else {}), **settings_, **axes}
    validate(tmp_path, {**raw, "options": {**raw["options"], "t_end_te": 2.0, "samples_per_te": 20}, "sweep": sweep})


# ---------------------------------------------------------------- design files

CATALOGUE = load_catalogue()
HEADLINE_KEYS = [*HeadlineDesign.edge_fields(), "fuel_l", "battery", "battery_packs"]
NAMES = ("propulsor", "battery", "engine", "generator")  # catalogue part names


def evaluate(data: dict, name: str) -> None:
    """A design evaluates to a result, or raises a one-line DesignError naming the file."""
    try:
        result = evaluate_design(data, f"{name}.toml", CATALOGUE)
    except DesignError as exc:
        message = str(exc)
        assert message.startswith(f"{name}.toml: ") and "\n" not in message, message
        return
    assert isinstance(result["endurance_min"], float) and isinstance(result["feasible"], bool)


@fuzz(600)
@given(data=st.data(), name=st.sampled_from(["hybrid_hexa_headline", "battery_hexa_headline"]), value=values)
def test_any_value_in_any_headline_field_evaluates_or_is_one_line(data, name, value):
    design = DESIGNS[name]
    key = data.draw(st.sampled_from(HEADLINE_KEYS + ["not_a_key"]))
    evaluate({**design, "design": {**design["design"], key: value}}, name)


@fuzz(50)
@given(data=st.data(), name=st.sampled_from(["hybrid_hexa_catalogue", "battery_hexa_catalogue"]), value=values)
def test_any_value_in_any_catalogue_design_field_evaluates_or_is_one_line(data, name, value):
    design = DESIGNS[name]
    table = data.draw(st.sampled_from(["design", "options"]))
    keys = [*CATALOGUE_KEYS, "battery_packs"] if table == "design" else list(SizingOptions.edge_fields())
    key = data.draw(st.sampled_from(keys))
    if key in NAMES:
        value = data.draw(st.text(max_size=40) | values)
    evaluate({**design, table: {**design.get(table, {}), key: value}}, name)


@pytest.mark.parametrize("key", NAMES)
def test_a_part_name_that_is_not_text_is_a_design_error(key):
    design = DESIGNS["hybrid_hexa_catalogue"]
    with pytest.raises(DesignError, match=f"expected a name"):
        evaluate_design({**design, "design": {**design["design"], key: {}}}, "d.toml", CATALOGUE)


@pytest.mark.parametrize("name", sorted(DESIGNS))
def test_design_files_through_the_cli(tmp_path, name):
    path = tmp_path / f"{name}.toml"
    path.write_text(tomli_w.dumps(DESIGNS[name]))
    assert check_cli(["evaluate", str(path), "--json"], path)[0] == (3 if "infeasible" in name else 0)
    path.write_text(tomli_w.dumps({**DESIGNS[name], "design": {**DESIGNS[name]["design"], "rotors": "six"}}))
    assert check_cli(["evaluate", str(path)], path)[0] == 2


@pytest.mark.parametrize("key, value", [("rotors", "six"), ("takeoff_mass_kg", [1, 2]), ("payload_kg", {"a": 1})])
def test_a_headline_figure_of_the_wrong_type_is_named(key, value):
    design = DESIGNS["hybrid_hexa_headline"]
    with pytest.raises(DesignError) as info:
        evaluate_design({**design, "design": {**design["design"], key: value}}, "d.toml", CATALOGUE)
    assert f"design.{key}" in str(info.value) and "expected a number" in str(info.value)
