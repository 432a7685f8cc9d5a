"""benchmarks/eval_share.py: the share of each finished RL cell its evaluations took."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

_SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "eval_share.py"


def _load():
    spec = importlib.util.spec_from_file_location("eval_share", _SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _cell(root: Path, cell: str, status: str, seconds: float, evaluations: list[float]) -> None:
    (root / "cells" / cell / "run").mkdir(parents=True)
    record = {"status": status, "seconds": seconds, "machine": "AMD EPYC, 2 cores, AVX2"}
    (root / "cells" / cell / "cell.json").write_text(json.dumps(record))
    history = {"evaluations": [{"frames": 10 * (i + 1), "seconds": s} for i, s in enumerate(evaluations)]}
    (root / "cells" / cell / "run" / "evaluations.json").write_text(json.dumps(history))


def test_each_done_cell_of_the_method_with_its_evaluations_share_and_the_median_per_task(tmp_path):
    share = _load()
    _cell(tmp_path, "bowl/td3-fast/default/seed0", "done", 180.0, [60.0, 30.0])
    _cell(tmp_path, "bowl/td3-fast/default/seed1", "done", 100.0, [70.0])
    _cell(tmp_path, "bowl/td3-fast/default/seed2", "running", 100.0, [10.0])  # not done: left out
    _cell(tmp_path, "bowl/dmpo-fast/default/seed0", "done", 100.0, [10.0])  # another method
    shares = share.cell_shares(tmp_path, "td3-fast")
    assert [(s["cell"], s["evaluations"]) for s in shares] == [
        ("bowl/td3-fast/default/seed0", 2),
        ("bowl/td3-fast/default/seed1", 1),
    ]
    table = share.markdown(shares)
    assert "| bowl/td3-fast/default/seed0 | AMD EPYC, 2 cores, AVX2 | 3.0 | 2 | 1.5 | 50 % |" in table
    assert table.endswith("| bowl | 2 | 60 % |")  # the median of 50 % and 70 %
