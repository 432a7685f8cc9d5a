"""Shared test setup: headless rendering, one torch thread per xdist worker, paths to shared test data."""

import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402

# Two xdist workers on a 2-core machine: one thread each avoids oversubscription.
torch.set_num_threads(1)

TEST_DATA = Path(__file__).parent / "testdata"
SHARED_ADROIT = Path(__file__).resolve().parents[2] / "shared" / "data" / "adroit"


@pytest.fixture
def testdata() -> Path:
    """The folder of small test artifacts committed with the tests."""
    return TEST_DATA


@pytest.fixture
def shared_adroit() -> Path:
    """The DAPG policies and human demos in ../shared/data/adroit (tests using it skip when it is absent)."""
    if not SHARED_ADROIT.is_dir():
        pytest.skip(f"shared Adroit data not found at {SHARED_ADROIT}")
    return SHARED_ADROIT
