"""Fixtures of the BC tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.bc.test_trainer import collect_pick


@pytest.fixture(scope="module")
def pick_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three real scripted Pick demos at 32 px (one view), recorded once per test module."""
    return collect_pick(tmp_path_factory.mktemp("pick") / "pick32.h5")
