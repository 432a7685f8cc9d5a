import json

from rrlfd.cli import main


def test_help_lists_commands(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for name in ("envs", "rollout", "collect", "train-bc", "eval", "train-residual", "quickstart"):
        assert name in out


def test_unknown_command(capsys):
    assert main(["fly"]) == 2
    assert "unknown command 'fly'" in capsys.readouterr().err


def test_envs_lists_all_tasks(capsys):
    assert main(["envs", "--image-size", "32"]) == 0
    out = capsys.readouterr().out
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["tasks"] == ["bowl", "door", "hammer", "pen", "pick", "push", "relocate"]
    assert "depth uint8[32, 32]" in out and "rgb uint8[32, 32, 3]" in out


def test_rollout_expert(tmp_path, capsys):
    video = tmp_path / "pick.mp4"
    code = main(["rollout", "--task", "pick", "--episodes", "2", "--seed", "3", "--image-size", "32",
                 "--video", str(video)])  # fmt: skip
    assert code == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(line) >= {"task", "episodes", "success_rate", "mean_length", "steps_per_s"}
    assert line["task"] == "pick" and line["episodes"] == 2 and line["success_rate"] == 1.0
    assert video.stat().st_size > 1000


def test_rollout_bad_input_is_one_line(capsys):
    assert main(["rollout", "--task", "door"]) == 2  # Adroit expert needs --expert
    err = capsys.readouterr().err.strip()
    assert "--expert" in err and "\n" not in err


def test_a_scripts_errors_are_one_line_as_the_clis(capsys):
    from rrlfd.errors import DataError, report_errors

    def fail() -> None:
        raise DataError("no such\n  file; pass another.")

    assert report_errors(lambda: print("ok")) == 0
    assert report_errors(fail) == 2
    captured = capsys.readouterr()
    assert captured.out == "ok\n" and captured.err == "error: no such file; pass another.\n"
