"""Presets load for every kind without importing any study."""

import subprocess
import sys
from pathlib import Path

from hybriddesign import presets

ROOT = Path(__file__).resolve().parents[1]


def test_every_preset_kind_loads_in_a_fresh_interpreter_without_the_studies():
    """``presets.load`` finds the rig kinds (``powertrain.rigs``) by itself: no study module imported."""
    script = (
        "import sys\n"
        "from hybriddesign import presets\n"
        "for kind, names in presets.names().items():\n"
        "    for name in names:\n"
        "        presets.load(kind, name)\n"
        "print(sorted(presets.names()))\n"
        "print(sorted(m for m in sys.modules if m.startswith('hybriddesign.studies')))\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True,
                         cwd=ROOT, env={"PYTHONPATH": str(ROOT), "PATH": ""}).stdout.splitlines()
    folders = sorted(p.name for p in presets.PRESET_DIR.iterdir() if p.is_dir() and any(p.glob("*.toml")))
    assert out[0] == str(folders) and {"buck_cascade", "load_sharing"} <= set(folders)
    assert out[1] == "[]"
