"""BC training: overfitting one episode, resume = uninterrupted, split/stats reproducibility, logs, errors."""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np
import pytest
from safetensors.torch import load_file

from rrlfd import keys as rk
from rrlfd.bc import BC_PRESETS, BCConfig, load_bc_policy, rebuild_norm_stats, train_bc
from rrlfd.bc.config import cpu_has_native_bf16
from rrlfd.data import DataSplit, NormStats, gripper_labels, open_dataset, stack_indices
from rrlfd.data.collect import CollectConfig, collect_demos
from rrlfd.errors import ConfigError, DataError, MissingFileError
from rrlfd.metrics import MetricsLogger
from rrlfd.runs import read_json, read_yaml

IMAGE_SIZE = 32
TIMING_COLUMNS = ("charts/samples_per_s", "charts/elapsed_s")


def collect_pick(path: Path, episodes: int = 3, image_size: int = IMAGE_SIZE) -> Path:
    """Record real scripted Pick demos (one view) into ``path``."""
    config = CollectConfig(task="pick", episodes=episodes, out=path, image_size=image_size, viewpoints=1)
    collect_demos(config, progress=False)
    return path


def tiny(**overrides: object) -> BCConfig:
    """The tiny preset with overrides (``data_*`` keys go to the data config)."""
    base = BC_PRESETS["tiny"]
    data = {k[len("data_") :]: v for k, v in overrides.items() if k.startswith("data_")}
    rest = {k: v for k, v in overrides.items() if not k.startswith("data_")}
    data_cfg = rest.pop("data", base.data)
    return dataclasses.replace(base, data=dataclasses.replace(data_cfg, **data), **rest)  # type: ignore[arg-type]


def read_metrics(run: Path) -> list[dict[str, str]]:
    with (run / "metrics.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def episode_obs(data: Path, index: int, keys: tuple[str, ...]) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The FrameStack observations of every step of one episode (as a batch) and its recorded actions."""
    with open_dataset(data) as reader:
        episode = reader.episode(index)
    stacks = stack_indices([episode.length], 3)  # [T, 3], the first frame repeated at the start
    obs = {key: episode.obs[key] for key in keys}
    obs[rk.DEPTH] = episode.obs[rk.DEPTH][:, 0][stacks]  # [T, 3, S, S]
    return obs, episode.actions


def test_tiny_run_overfits_one_episode(pick_data: Path, tmp_path: Path) -> None:
    cfg = tiny(
        epochs=20,
        batch_size=16,
        max_batches_per_epoch=None,
        data_max_episodes=1,
        data_augment=False,
        data_split_seed=None,  # the last 5 % of the episode is validation, as the original
        data_val_size=0.05,
    )
    summary = train_bc(cfg, pick_data, tmp_path / "run", progress=False)
    assert summary["finished"] and summary["epochs"] == 20
    losses = [float(row["train/loss"]) for row in read_metrics(tmp_path / "run")[1:]]
    assert losses[-1] < 0.1 * losses[0], losses

    policy = load_bc_policy(tmp_path / "run", checkpoint="last")
    obs, actions = episode_obs(pick_data, 0, policy.observation.proprio_keys)
    env_action = policy.base_outputs(obs).env_action.numpy()  # [T, 4]: grip, linear velocity (3)
    std = policy.action_std.numpy()
    error = np.abs(env_action[:, 1:] - actions[:, 1:]) / std[1:]  # in demo standard deviations
    assert error.mean() < 0.5, error.mean()
    labels = gripper_labels(obs[rk.GRIP_VELOCITY][:, 0], [0])[:, 0]  # the training labels (1 = close)
    assert set(np.unique(env_action[:, 0])) <= {-2.0, 2.0}
    assert np.mean((env_action[:, 0] < 0) == labels) > 0.85


@pytest.mark.filterwarnings("ignore:bf16 autocast on this CPU")
def test_resume_equals_uninterrupted_run(pick_data: Path, tmp_path: Path) -> None:
    cfg = tiny(epochs=3, bf16=True, channels_last=True)  # the cpu preset's precision path
    full = train_bc(cfg, pick_data, tmp_path / "full", progress=False)
    part = train_bc(cfg, pick_data, tmp_path / "part", progress=False, max_epochs_this_call=1)
    assert not part["finished"] and part["epochs"] == 1 and not (tmp_path / "part" / "summary.json").exists()
    # A process killed after logging epoch 2 but before saving its state leaves a row that must go.
    with (tmp_path / "part" / "metrics.csv").open("a") as f:
        f.write("2" + ",0.5" * (len(read_metrics(tmp_path / "part")[0]) - 1) + "\n")
    resumed = train_bc(cfg, pick_data, tmp_path / "part", progress=False)
    assert resumed["finished"] and resumed["resumed"] and resumed["epochs"] == 3

    for name in ("last", "best"):
        a = load_file(tmp_path / "full" / "checkpoints" / f"{name}.safetensors")
        b = load_file(tmp_path / "part" / "checkpoints" / f"{name}.safetensors")
        assert a.keys() == b.keys() and all(bool((a[k] == b[k]).all()) for k in a), name
    for key in ("best_epoch", "best_val_loss", "final_train_loss", "final_val_loss", "samples"):
        assert full[key] == resumed[key], key
    rows_full, rows_part = read_metrics(tmp_path / "full"), read_metrics(tmp_path / "part")
    assert [row["epoch"] for row in rows_part] == ["0", "1", "2", "3"]
    strip = [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in rows_full]
    assert strip == [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in rows_part]


def test_split_and_stats_are_reproducible_from_the_run(pick_data: Path, tmp_path: Path) -> None:
    cpu = BC_PRESETS["cpu"]
    cfg = tiny(epochs=1, data=dataclasses.replace(cpu.data, val_size=1))  # by episode, seeded: 1 held out
    train_bc(cfg, pick_data, tmp_path / "run", progress=False)
    split = DataSplit.from_dict(read_json(tmp_path / "run" / "split.json"))
    with open_dataset(pick_data) as reader:
        lengths = reader.episode_lengths
    assert split.by == "episode" and split.seed == 0 and split.episode_lengths == lengths
    starts = np.concatenate([[0], np.cumsum(lengths)])
    held_out = [e for e in range(3) if split.val_mask[starts[e]]]
    assert len(held_out) == 1 and split.val_mask[starts[held_out[0]] : starts[held_out[0] + 1]].all()

    stored = NormStats.from_dict(read_json(tmp_path / "run" / "checkpoints" / "best.json")["norm_stats"])
    assert rebuild_norm_stats(tmp_path / "run") == stored  # exact float equality, every key
    assert stored.num_samples == sum(lengths) - lengths[held_out[0]]


def test_logs_config_and_run_files(pick_data: Path, tmp_path: Path) -> None:
    summary = train_bc(tiny(), pick_data, tmp_path / "run", preset="tiny", progress=False)
    run = tmp_path / "run"
    assert read_json(run / "summary.json") == summary
    assert set(summary) >= {"best_epoch", "best_val_loss", "epochs", "train_seconds", "samples", "run_dir"}
    assert summary["samples"] == 2 * 3 * 8  # tiny: 2 epochs of 3 batches of 8
    rows = read_metrics(run)
    assert [row["epoch"] for row in rows] == ["0", "1", "2"] and rows[0]["train/loss"] == ""
    for key in ("train/loss", "train/l2", "train/ce", "train/grip_accuracy", "val/loss", "val/l2", "val/ce"):
        assert float(rows[-1][key]) >= 0, key
    assert float(rows[-1]["charts/samples_per_s"]) > 0
    best = min(range(3), key=lambda e: float(rows[e]["val/loss"]))
    assert summary["best_epoch"] == best and read_json(run / "checkpoints" / "best.json")["epoch"] == best
    assert list((run / "tb").glob("events.out.tfevents.*"))
    config = read_yaml(run / "config.yaml")
    assert config["preset"] == "tiny" and config["config"]["image_size"] == IMAGE_SIZE
    assert BCConfig.from_dict(config["config"]) == dataclasses.replace(tiny(), image_size=IMAGE_SIZE)
    assert read_json(run / "run.json") == {
        "kind": "bc",
        "task": "pick",
        "env": {"image_size": IMAGE_SIZE, "camera": "mime", "frame_stack": 3},
    }


def test_existing_runs_are_reported_or_refused(pick_data: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    first = train_bc(tiny(), pick_data, run, progress=False)
    weights = run / "checkpoints" / "last.safetensors"
    stamp = weights.stat().st_mtime_ns
    again = train_bc(tiny(), pick_data, run, progress=False, resume=False)
    assert again["existing"] and again["best_val_loss"] == first["best_val_loss"]
    assert weights.stat().st_mtime_ns == stamp  # reported, not retrained
    with pytest.raises(
        ConfigError, match=r"holds a different run \(config.epochs: 2 -> 3\); pass a new `--out`"
    ):
        train_bc(tiny(epochs=3), pick_data, run, progress=False)

    unfinished = tmp_path / "unfinished"
    train_bc(tiny(), pick_data, unfinished, progress=False, max_epochs_this_call=1)
    with pytest.raises(ConfigError, match="unfinished run of this config; pass `--resume`"):
        train_bc(tiny(), pick_data, unfinished, progress=False, resume=False)

    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="is not an rrlfd run"):
        train_bc(tiny(), pick_data, other, progress=False)


def test_bad_data_is_a_clear_error(pick_data: Path, tmp_path: Path) -> None:
    with pytest.raises(MissingFileError, match="no dataset at"):
        train_bc(tiny(), tmp_path / "absent.h5", tmp_path / "a", progress=False)
    with pytest.raises(DataError, match="holds demonstrations of task 'pick', not 'door'"):
        train_bc(tiny(), pick_data, tmp_path / "b", task="door", progress=False)
    pattern = r"recorded at 32 px, but training asks for 64 px.*`rrlfd collect --task pick --image-size 64"
    with pytest.raises(ConfigError, match=pattern):
        train_bc(tiny(image_size=64), pick_data, tmp_path / "c", progress=False)
    with pytest.raises(ConfigError, match="recorded at 32 px, but training asks for 240 px"):
        train_bc(
            BC_PRESETS["paper"], pick_data, tmp_path / "d", progress=False
        )  # paper: the original's 240 px
    assert not (tmp_path / "c").exists()


def test_config_rejects_bad_values() -> None:
    with pytest.raises(ConfigError, match="`epochs` and `batch_size` must be at least 1; got epochs=0"):
        BCConfig(epochs=0)
    with pytest.raises(ConfigError, match="`image_size` must be a size, 'original' or None; got 'big'"):
        BCConfig(image_size="big")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="`l2_weight` must be in"):
        BCConfig(l2_weight=1.5)
    with pytest.raises(ConfigError, match="`select_by` must be one of"):
        BCConfig(select_by="reward")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="`select_episodes` must be at least 1; got 0"):
        BCConfig(select_by="success", select_episodes=0)
    assert BC_PRESETS["paper"].expected_image_size("ur5") == 240
    assert BC_PRESETS["paper"].expected_image_size("adroit") == 128
    assert BC_PRESETS["cpu"].expected_image_size("ur5") is None
    assert BC_PRESETS["cpu"].bf16 == cpu_has_native_bf16() and BC_PRESETS["cpu"].channels_last


def test_metrics_logger_adds_columns_and_resumes(tmp_path: Path) -> None:
    path = tmp_path / "metrics.csv"
    with MetricsLogger(path, tmp_path / "tb", step_key="epoch") as logger:
        logger.write(0, {"val/loss": 2.0})
        logger.write(1, {"train/loss": 1.5, "val/loss": 1.0})
        logger.write(2, {"train/loss": 0.5, "val/loss": None})
    with path.open() as f:
        assert f.read().splitlines() == ["epoch,val/loss,train/loss", "0,2.0,", "1,1.0,1.5", "2,,0.5"]
    with MetricsLogger(path, None, step_key="epoch", resume_after=1) as logger:
        logger.write(2, {"train/loss": 0.25})
    assert [row["train/loss"] for row in logger.rows] == ["", "1.5", "0.25"]
    with pytest.raises(DataError, match="no `step` column"):
        MetricsLogger(path, None, resume_after=0)


def test_select_by_success_keeps_the_epoch_of_most_successes(
    pick_data: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    scored = iter([0.5, 0.0, 0.5])  # epochs 1, 2, 3: 1 and 3 tie, the lower validation loss wins
    monkeypatch.setattr("rrlfd.bc.selection.Rollouts.success", lambda self: next(scored))
    summary = train_bc(tiny(epochs=3, select_by="success"), pick_data, tmp_path / "run", progress=False)
    rows = read_metrics(tmp_path / "run")
    assert [row["select/success"] for row in rows] == ["", "0.5", "0.0", "0.5"]  # epoch 0 is not rolled out
    val = {int(row["epoch"]): float(row["val/loss"]) for row in rows}
    expected = 1 if val[1] <= val[3] else 3
    assert (summary["best_epoch"], summary["best_success"]) == (expected, 0.5)
    assert summary["select_by"] == "success"
    assert summary["best_val_loss"] == pytest.approx(val[expected], rel=1e-6)
    assert read_json(tmp_path / "run" / "checkpoints" / "best.json")["epoch"] == expected
    by_loss = train_bc(tiny(epochs=3), pick_data, tmp_path / "by_loss", progress=False)
    assert by_loss["best_success"] is None and by_loss["best_epoch"] == min(val, key=val.get)


def test_select_by_success_rolls_out_the_last_checkpoint_and_resumes(pick_data: Path, tmp_path: Path) -> None:
    cfg = tiny(epochs=2, select_by="success", select_episodes=2)
    full = train_bc(cfg, pick_data, tmp_path / "full", progress=False)
    train_bc(cfg, pick_data, tmp_path / "part", progress=False, max_epochs_this_call=1)
    resumed = train_bc(cfg, pick_data, tmp_path / "part", progress=False)
    successes = [row["select/success"] for row in read_metrics(tmp_path / "full")]
    assert successes[0] == "" and all(0.0 <= float(s) <= 1.0 for s in successes[1:])
    assert successes == [row["select/success"] for row in read_metrics(tmp_path / "part")]
    for key in ("best_epoch", "best_success", "best_val_loss"):
        assert full[key] == resumed[key], key
    assert read_yaml(tmp_path / "full" / "config.yaml")["config"]["select_episodes"] == 2
