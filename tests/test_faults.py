"""A killed and restarted run loses nothing: benchmarks/faults.py's harness with 2 SIGKILLs per command."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

_HARNESS = Path(__file__).resolve().parents[1] / "benchmarks" / "faults.py"


def _load_harness():
    spec = importlib.util.spec_from_file_location("faults_harness", _HARNESS)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the class is built
    spec.loader.exec_module(module)
    return module


faults = _load_harness()

# The weights equal the uninterrupted run's where benchmarks/faults.py found them equal under SIGKILL.
_WEIGHTS_EQUAL = {"train-bc": True, "train-residual": True}


@pytest.fixture(scope="module")
def out(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("faults")
    faults.prepare_inputs(out)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("name", ["train-bc", "train-residual"])
def test_killed_run_resumes_without_loss(out: Path, name: str) -> None:
    outcome = faults.run_case(faults.make_cases(out)[name], out, kills=2, signal_name="KILL", seed=0)
    check = outcome.check
    assert outcome.kills == 2
    assert outcome.completed, faults.findings([outcome])
    assert (check.lost, check.duplicated, check.corrupted) == (0, 0, 0), check.notes
    assert check.counters_exact, check.notes
    assert not outcome.failures(), outcome.failures()
    if _WEIGHTS_EQUAL[name]:
        assert check.weights_equal, check.notes
