"""Every shipped input is valid: the study configs (each sweep point too) and the example designs."""

from __future__ import annotations

import pytest

from hybriddesign.sizing.headline import evaluate_file
from hybriddesign.studies import config as cfg
from hybriddesign.studies.registry import kinds
from hybriddesign.studies.sweep import check_points

from conftest import REPO_ROOT

STUDIES = sorted((REPO_ROOT / "studies").glob("*.toml"))
DESIGNS = sorted((REPO_ROOT / "examples" / "designs").glob("*.toml"))


def test_the_shipped_inputs_are_found():
    assert len(STUDIES) >= 10 and len(DESIGNS) >= 4


@pytest.mark.parametrize("path", STUDIES, ids=lambda p: p.stem)
def test_shipped_study_loads_validates_and_resolves(path):
    config = cfg.load(path)
    assert config.study.name and config.study.kind in kinds()
    assert cfg.load(config.resolved()).study == config.study  # the resolved config reruns the same study
    if config.sweep is not None:
        assert check_points(config) == []


@pytest.mark.parametrize("path", DESIGNS, ids=lambda p: p.stem)
def test_example_design_evaluates(path):
    result = evaluate_file(path)
    assert result["endurance_min"] > 0 and set(result["slacks"])
