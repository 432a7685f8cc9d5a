"""`rrlfd train-residual`: nested config flags over presets, short aliases, `--config` round trips, bases."""

import csv
import json
from dataclasses import replace
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from rrlfd.cli import _expand_aliases, _parse, main
from rrlfd.commands import train_residual
from rrlfd.rl.residual.config import RESIDUAL_PRESETS
from rrlfd.runs import read_yaml

TINY = ["--preset", "tiny", "--no-progress", "--residual.eval-workers", "1"]


def _parsed(*flags):
    return _parse(train_residual, ["--base", "scripted", "--out", "out", *flags], "rrlfd train-residual")


@pytest.mark.parametrize("preset", sorted(RESIDUAL_PRESETS))
def test_each_preset_is_the_default_of_every_field(preset):
    args = _parsed("--preset", preset)
    assert (args.residual, args.dmpo) == (RESIDUAL_PRESETS[preset].residual, RESIDUAL_PRESETS[preset].dmpo)


def test_nested_flags_and_short_forms_override_the_preset():
    args = _parsed(
        "--preset", "fast", "--frames", "500", "--c=0.3", "--seed", "4", "--dmpo.discount", "0.995",
        "--residual.visible-state", "full", "--residual.no-base-features",
    )  # fmt: skip
    fast = RESIDUAL_PRESETS["fast"]
    assert args.residual == replace(
        fast.residual, frames=500, residual_scale=0.3, seed=4, visible_state="full", base_features=False
    )
    assert args.dmpo == replace(fast.dmpo, discount=0.995)


def test_the_loop_flags_have_short_forms():
    args = _parsed("--num-envs", "8", "--backend", "ray", "--actors", "3", "--device", "cuda")
    assert (args.residual.num_envs, args.residual.backend, args.residual.actors) == (8, "ray", 3)
    assert args.residual.device == "cuda"


def test_bc_is_the_short_form_of_base():
    assert _expand_aliases(["--bc", "runs/x", "--frames=3"], train_residual.ALIASES) == [
        "--base", "runs/x", "--residual.frames=3",
    ]  # fmt: skip


def test_a_scripted_base_trains_from_the_command_line_and_its_config_reproduces_the_run(tmp_path, capsys):
    first, second = tmp_path / "a", tmp_path / "b"
    argv = ["train-residual", "--base", "scripted:0.5", "--task", "pick", *TINY, "--frames", "120"]
    assert main([*argv, "--out", str(first), "--residual.eval-every", "60"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["base_run"] == "scripted:0.5" and summary["frames"] == 120
    assert summary["residual_inputs"] == "base action + robot state"  # a script has no features
    assert summary["learner"] == "dmpo" and summary["preset"] == "tiny"
    config = read_yaml(first / "config.yaml")
    assert config["residual"]["eval_every"] == 60 and config["preset"] == "tiny"

    assert (
        main(
            ["train-residual", "--config", str(first / "config.yaml"), "--out", str(second), "--no-progress"]
        )
        == 0
    )
    again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert read_yaml(second / "config.yaml") == config
    assert [again[k] for k in ("final_success", "learner_steps")] == [
        summary[k] for k in ("final_success", "learner_steps")
    ]
    first_rows = (first / "metrics.csv").read_text().splitlines()
    assert (second / "metrics.csv").read_text().splitlines()[0] == first_rows[0]

    # The run's policy evaluates from its directory: the scripted base is rebuilt from `base_run`.
    videos = tmp_path / "videos"
    argv = ["eval", "--policy", str(second), "--episodes", "2", "--workers", "1", "--video", str(videos)]
    assert main([*argv, "--no-progress"]) == 0
    evaluated = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert evaluated["kind"] == "residual" and evaluated["learner"] == "dmpo"
    assert evaluated["residual_inputs"] == "base action + robot state"
    _check_evaluation_files(evaluated, second / "eval" / "seed5000_n2")


def _check_evaluation_files(printed: dict, eval_dir: Path) -> None:
    """Check that `rrlfd eval`'s line is what it wrote: summary.json, a row and a video per episode."""
    written = json.loads((eval_dir / "summary.json").read_text())
    shown = {key: value for key, value in written.items() if key != "per_seed_success"}
    assert {key: printed[key] for key in shown} == shown
    assert printed["episodes_csv"] == str(eval_dir / "episodes.csv")
    with (eval_dir / "episodes.csv").open() as f:
        episodes = list(csv.DictReader(f))
    assert [int(e["seed"]) for e in episodes] == [5000, 5001] and printed["episodes"] == 2
    successes, lengths = [e["success"] == "1" for e in episodes], [int(e["length"]) for e in episodes]
    assert written["per_seed_success"] == {"5000": successes[0], "5001": successes[1]}
    assert printed["success_rate"] == sum(successes) / 2 and printed["mean_length"] == sum(lengths) / 2
    # One video per episode (both are filmed: `--num-videos` is 5), named by its seed and outcome: the
    # frame after the reset, then one per step, at the render size of a state-only UR5 env (240 px).
    tags = ["success" if s else "failure" for s in successes]
    names = [f"seed{e['seed']}_{tag}.mp4" for e, tag in zip(episodes, tags, strict=True)]
    assert [Path(v).name for v in printed["videos"]] == names
    for video, length in zip(printed["videos"], lengths, strict=True):
        frames = iio.imread(video)
        assert frames.shape == (length + 1, 240, 240, 3) and frames.dtype == np.uint8
        assert frames.std() > 0  # a picture, not a blank frame


@pytest.mark.parametrize(
    ("base", "message"),
    [
        ("scripted", "needs `--task`"),
        ("scripted:loud", "noise must be a number"),
        ("python:nowhere", "python:package.module:factory"),
        ("nothing-here", "unknown base"),
    ],
)
def test_bad_bases_are_one_line_errors(tmp_path, capsys, base, message):
    argv = ["train-residual", "--base", base, "--out", str(tmp_path / "r"), *TINY]
    if base != "scripted":
        argv += ["--task", "pick"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and message in err and "\n" not in err
    assert not (tmp_path / "r").exists()


def user_base_factory(task):
    """A user's base factory: what `--base python:tests.test_cli_residual:user_base_factory` calls."""
    from rrlfd.rl.residual import ScriptedBase

    return ScriptedBase(task, action_noise=0.2)


def test_a_python_factory_is_a_base(tmp_path, capsys):
    out = tmp_path / "r"
    base = "python:tests.test_cli_residual:user_base_factory"
    argv = ["train-residual", "--base", base, "--task", "pick", "--out", str(out), *TINY, "--frames", "60"]
    assert main([*argv, "--residual.eval-every", "60"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["base_run"] == base
    assert Path(out / "checkpoints" / "final.safetensors").is_file()
