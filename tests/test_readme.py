"""The README's Python example runs as written (at the tiny preset it names)."""

import re
from pathlib import Path

from rrlfd.cli import main

README = Path(__file__).resolve().parents[1] / "README.md"


def test_the_python_example_trains_a_residual_on_a_scripted_base(tmp_path, monkeypatch, capsys):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert len(blocks) == 1 and len(blocks[0].strip().splitlines()) <= 6
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(blocks[0], str(README), "exec"), namespace)  # noqa: S102
    summary = namespace["summary"]
    assert summary["frames"] == 300 and summary["base_run"] == "None"
    assert summary["residual_inputs"] == "base action + robot state"
    run = tmp_path / "runs" / "pick_scripted_res"
    assert (run / "checkpoints" / "final.safetensors").is_file()
    # A base built in Python is not named in the run, so `--config` cannot rebuild it: one line, exit 2.
    assert (
        main(["train-residual", "--config", str(run / "config.yaml"), "--out", str(tmp_path / "again")]) == 2
    )
    assert "built in Python" in capsys.readouterr().err
