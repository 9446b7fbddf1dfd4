"""The rooms' import rules (docs/architecture.md), checked on the source.

``models`` imports nothing above it; ``powertrain`` only ``models``; ``optim`` no room;
``control``, ``mission``, ``identify`` and ``optim`` never ``sim`` or ``studies``; no
``Params`` subclass outside ``models/`` and ``powertrain/``, but for ``sizing/``'s records
of a design file and its options (edge records with unit-suffixed keys, which is what
``Params`` reads; sizing vocabulary does not belong in the physics room).
"""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "hybriddesign"
ROOMS = ("models", "powertrain", "optim", "control", "mission", "identify", "sizing", "sim", "studies", "report")
MAY_IMPORT = {
    "models": {"models"},
    "powertrain": {"models"},
    "optim": set(),
    "control": {"models", "powertrain", "optim"},
    "mission": {"models", "powertrain", "control", "optim"},
    "identify": {"models", "powertrain", "optim"},
    "sizing": {"models", "powertrain", "optim"},
    "sim": {"models", "powertrain", "control"},
    "report": set(),
}


def modules(room):
    return sorted((PACKAGE / room).rglob("*.py"))


def imported_rooms(path):
    """The rooms (and top-level modules such as ``presets``) a source file imports."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        for name in names:
            parts = name.split(".")
            if parts[0] == "hybriddesign" and len(parts) > 1:
                found.add(parts[1])
    return found


@pytest.mark.parametrize("room", sorted(MAY_IMPORT))
def test_room_imports_only_what_it_may(room):
    allowed = MAY_IMPORT[room] | {room}
    bad = {str(p.relative_to(PACKAGE)): sorted(imported_rooms(p) - allowed) for p in modules(room)}
    assert {k: v for k, v in bad.items() if v} == {}


def test_no_params_subclass_outside_models_and_powertrain():
    found = []
    for path in PACKAGE.rglob("*.py"):
        if path.relative_to(PACKAGE).parts[0] in ("models", "powertrain", "sizing"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef):
                bases = {b.id if isinstance(b, ast.Name) else getattr(b, "attr", "") for b in node.bases}
                if "Params" in bases:
                    found.append(f"{path.relative_to(PACKAGE)}:{node.name}")
    assert found == []


def test_the_rule_table_covers_every_room():
    rooms = {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert rooms - {"data"} == set(ROOMS)
