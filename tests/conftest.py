"""Shared fixtures: paths resolved from this file, so the suite runs from any working directory."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository checkout the tests belong to (holds studies/, examples/, hybriddesign/)."""
    return REPO_ROOT
