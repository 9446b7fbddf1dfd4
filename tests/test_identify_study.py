"""The ``identify`` study kind: shipped studies fit, report against the truth and write a loadable preset."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from hybriddesign import presets
from hybriddesign.studies.runner import run_study

STUDIES = Path(__file__).resolve().parent.parent / "studies"


@pytest.mark.parametrize("component", ["propulsor", "generator", "battery"])
def test_shipped_identify_study_writes_the_shipped_calibrated_preset(tmp_path, component):
    run = run_study(STUDIES / f"identify_{component}.toml", out=tmp_path)
    m = run.metrics
    assert m["converged"] == 1 and m["identified"] == 1 and m["n_points"] > 10
    assert m["max_rel_error_vs_truth"] < 0.01 and m["truth_within_ci"] >= 0.5
    options = tomllib.loads((STUDIES / f"identify_{component}.toml").read_text())["options"]
    written = run.path / "files" / f"{options['preset_name']}.toml"
    shipped = presets.PRESET_DIR / component / written.name
    assert tomllib.loads(written.read_text())["values"] == tomllib.loads(shipped.read_text())["values"]
    fitted = presets.load(component, options["preset_name"])
    for key, value in m.items():
        if key.startswith(f"fit_{component}_"):
            assert getattr(fitted, key[len(f"fit_{component}_"):]) == pytest.approx(value, rel=1e-12)


def test_degenerate_data_fail_the_study_naming_the_parameter(tmp_path):
    config = tomllib.loads((STUDIES / "identify_generator.toml").read_text())
    flat = tmp_path / "flat.csv"
    flat.write_text("speed_rpm,voltage_v\n" + "".join(f"{1000 + i},{0.0}\n" for i in range(10)))
    config["options"]["data"] = str(flat)
    with pytest.raises(Exception, match="too little to identify generator.kv"):
        run_study(config, out=tmp_path)
