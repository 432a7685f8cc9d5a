"""The README's Python example runs as written (at the tiny preset it names)."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_the_python_example_trains_a_residual_on_a_scripted_base(tmp_path, monkeypatch):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert len(blocks) == 1 and len(blocks[0].strip().splitlines()) <= 6
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(blocks[0], str(README), "exec"), namespace)  # noqa: S102
    summary = namespace["summary"]
    assert summary["frames"] == 300 and summary["base_run"] == "None"
    assert summary["residual_inputs"] == "base action + robot state"
    assert (tmp_path / "runs" / "pick_scripted_res" / "checkpoints" / "final.safetensors").is_file()
