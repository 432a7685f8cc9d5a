"""Ingestion of existing Adroit demos: the hand_dapg pickle format (safe loading, replay, success rules) and
Minari datasets (state-based re-rendering and open-loop replay)."""

from __future__ import annotations

import os
import pickle
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from rrlfd import keys as rk
from rrlfd.data import _replay, open_dataset
from rrlfd.data import ingest as ingest_module
from rrlfd.data.ingest import (
    HandDapgIngestConfig,
    dapg_success,
    ingest_hand_dapg,
    load_hand_dapg_demos,
    recorded_goal_flags,
    success_threshold,
)
from rrlfd.data.ingest_minari import MinariIngestConfig, ingest_minari, load_minari_dataset
from rrlfd.envs import make_env
from rrlfd.errors import ConfigError, DataError, MissingFileError

S = 16  # image size: the replay logic does not depend on it
DOOR_QPOS_COLUMNS = slice(0, 29)  # v1/v0 door observation: qpos[1:-2], latch, hinge (no site positions)


# ----------------------------------------------------------------------------------------------------------
# Builders shared with test_export.py and test_cli_data.py.


def v1_door_rollout(steps: int, seed: int) -> dict:
    """Random actions in Gymnasium-Robotics' own AdroitHandDoor-v1, recorded as a hand_dapg demo dict.

    Actions are float32 values (what a dataset stores), so that a replay is exact. ``states`` and ``goals``
    (per-step v1 state dicts and success flags, T + 1 of each) are extra, for building Minari datasets.
    """
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    env = gym.make("AdroitHandDoor-v1")
    obs, _ = env.reset(seed=seed)
    raw = env.unwrapped
    rng = np.random.default_rng(seed)
    observations, actions, rewards = [obs], [], []
    states, goals = [raw.get_env_state()], [False]
    for _ in range(steps):
        action = rng.uniform(-1.0, 1.0, size=28).astype(np.float32).astype(np.float64)
        obs, reward, _, _, info = env.step(action)
        observations.append(obs)
        actions.append(action)
        rewards.append(reward)
        states.append(raw.get_env_state())
        goals.append(bool(info["success"]))
    env.close()
    return {
        "observations": np.asarray(observations[:-1]),
        "actions": np.asarray(actions),
        "rewards": np.asarray(rewards),
        "init_state_dict": states[0],
        "all_observations": np.asarray(observations),
        "states": {key: np.stack([s[key] for s in states]) for key in states[0]},
        "goals": np.asarray(goals),
        "seed": seed,
    }


def write_hand_dapg_pickle(path: Path, demos: list[dict], protocol: int = 3) -> Path:
    """Write demos in the hand_dapg format (only its four keys)."""
    keys = ("observations", "actions", "rewards", "init_state_dict")
    with path.open("wb") as file:
        pickle.dump([{key: demo[key] for key in keys} for demo in demos], file, protocol=protocol)
    return path


def write_minari_door_dataset(
    root: Path, dataset_id: str, rollouts: list[dict], with_states: list[bool]
) -> None:
    """A local Minari dataset of v1 door rollouts; episodes with ``with_states`` carry Minari-D4RL infos.

    Each episode's seed is its rollout's reset seed, so an open-loop replay from ``reset(seed)`` is exact.
    """
    import minari
    from minari.data_collector import EpisodeBuffer

    buffers = []
    for index, (rollout, states) in enumerate(zip(rollouts, with_states, strict=True)):
        steps = len(rollout["actions"])
        infos = {"state": rollout["states"], "success": rollout["goals"]} if states else {}
        buffers.append(
            EpisodeBuffer(
                id=index,
                seed=rollout["seed"],
                observations=rollout["all_observations"],
                actions=rollout["actions"].astype(np.float32),
                rewards=list(rollout["rewards"]),
                terminations=[False] * steps,
                truncations=[False] * (steps - 1) + [True],
                infos=infos,
            )
        )
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root.resolve())
    try:
        env = gym.make("AdroitHandDoor-v1")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            minari.create_dataset_from_buffers(
                dataset_id, buffers, env=env, algorithm_name="random", jpeg_encoding=False
            )
        env.close()
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH")
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


# ----------------------------------------------------------------------------------------------------------
# The hand_dapg format.


class _Exploit:
    """Pickles as a call of ``os.remove`` (what a tampered demo file could do)."""

    def __init__(self, victim: Path) -> None:
        self.victim = victim

    def __reduce__(self) -> tuple:
        return os.remove, (str(self.victim),)


def test_a_forbidden_global_is_refused_without_running_it(tmp_path: Path) -> None:
    victim = tmp_path / "precious.txt"
    victim.write_text("keep me")
    path = tmp_path / "evil.pickle"
    with path.open("wb") as file:
        pickle.dump([{"observations": _Exploit(victim)}], file)
    with pytest.raises(DataError, match=r"refusing to unpickle the global (posix|os)\.remove"):
        load_hand_dapg_demos(path)
    assert victim.read_text() == "keep me"


@pytest.mark.parametrize("protocol", [2, 3, 5])
def test_demos_load_from_every_pickle_protocol(tmp_path: Path, protocol: int) -> None:
    rng = np.random.default_rng(0)
    demo = {
        "observations": rng.normal(size=(5, 39)),
        "actions": rng.normal(size=(5, 28)),
        "rewards": rng.normal(size=5),
        "init_state_dict": {"qpos": rng.normal(size=30), "qvel": np.zeros(30), "door_body_pos": np.ones(3)},
    }
    demos = load_hand_dapg_demos(write_hand_dapg_pickle(tmp_path / "d.pickle", [demo], protocol))
    assert len(demos) == 1 and demos[0].length == 5
    np.testing.assert_array_equal(demos[0].actions, demo["actions"])
    np.testing.assert_array_equal(demos[0].init_state_dict["qpos"], demo["init_state_dict"]["qpos"])


def test_malformed_demo_files_raise_data_errors(tmp_path: Path) -> None:
    with pytest.raises(MissingFileError, match="no hand_dapg demo file"):
        load_hand_dapg_demos(tmp_path / "absent.pickle")
    cases = {
        "not_a_list.pickle": {"observations": np.zeros((2, 39))},
        "missing_key.pickle": [{"observations": np.zeros((2, 39)), "actions": np.zeros((2, 28))}],
        "lengths.pickle": [
            {"observations": np.zeros((3, 39)), "actions": np.zeros((2, 28)), "init_state_dict": {}}
        ],
    }
    messages = ["not a non-empty list", "lacks init_state_dict", "expected observations"]
    for (name, content), message in zip(cases.items(), messages, strict=True):
        path = tmp_path / name
        path.write_bytes(pickle.dumps(content))
        with pytest.raises(DataError, match=message):
            load_hand_dapg_demos(path)
    (tmp_path / "junk.pickle").write_bytes(b"not a pickle at all")
    with pytest.raises(DataError, match="not a readable hand_dapg demo pickle"):
        load_hand_dapg_demos(tmp_path / "junk.pickle")


def test_recorded_goal_rules_of_the_v0_layouts() -> None:
    door = np.zeros((4, 39))
    door[:, 28] = [0.0, 1.349, 1.35, 1.6]
    np.testing.assert_array_equal(recorded_goal_flags("door", door, None), [False, False, True, True])

    pen = np.zeros((3, 45))
    pen[:, 33:36] = [1.0, 0.0, 0.0]
    pen[:, 36:39] = [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]  # the last points elsewhere
    pen[:, 39:42] = [[0.07, 0.0, 0.0], [0.08, 0.0, 0.0], [0.0, 0.0, 0.0]]  # the second is too far
    np.testing.assert_array_equal(recorded_goal_flags("pen", pen, None), [True, False, False])

    relocate = np.zeros((2, 39))
    relocate[:, 36:39] = [[0.0, 0.099, 0.0], [0.1, 0.0, 0.01]]
    np.testing.assert_array_equal(recorded_goal_flags("relocate", relocate, None), [True, False])

    hammer = np.zeros((3, 46))
    np.testing.assert_array_equal(
        recorded_goal_flags("hammer", hammer, np.array([27.0, 101.0, -3.0])), [0, 1, 0]
    )
    assert recorded_goal_flags("hammer", hammer, None) is None
    with pytest.raises(DataError, match="v0 layout needs at least 29"):
        recorded_goal_flags("door", np.zeros((2, 20)), None)

    assert (success_threshold("door"), success_threshold("pen")) == (25, 20)
    assert dapg_success("door", np.array([True] * 25)) == (False, True)
    assert dapg_success("door", np.array([True] * 26 + [False])) == (True, True)
    assert dapg_success("pen", np.array([True] * 21)) == (True, True)
    assert dapg_success("relocate", np.zeros(30, dtype=bool)) == (False, False)


@pytest.mark.parametrize("task", ["door", "hammer", "pen", "relocate"])
def test_recorded_rules_agree_with_the_env_goal_on_expert_rollouts(task: str, shared_adroit: Path) -> None:
    """Our full_state has the v0 layout and our dense reward is v0's, so the rules must match the env."""
    from rrlfd.experts import make_expert

    env = make_env(task, image_size=None, reward="dense")
    expert = make_expert(task, shared_adroit / f"{task}-v0.pickle")
    obs, _ = env.reset(seed=0)
    expert.reset(env)
    states, rewards, goals = [], [], []
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(expert.act(obs))
        states.append(obs[rk.FULL_STATE])
        rewards.append(reward - float(info[rk.INFO_SUCCESS]))  # drop the sparse term: the v0 shaped reward
        goals.append(info[rk.INFO_GOAL_ACHIEVED])
        done = terminated or truncated
    env.close()
    flags = recorded_goal_flags(task, np.asarray(states, dtype=np.float64), np.asarray(rewards))
    assert np.any(goals), "the expert should reach the goal on seed 0"
    np.testing.assert_array_equal(flags, goals)


# ----------------------------------------------------------------------------------------------------------
# hand_dapg ingestion.


@pytest.fixture(scope="module")
def door_rollouts() -> list[dict]:
    return [v1_door_rollout(steps=30, seed=3), v1_door_rollout(steps=20, seed=4)]


def test_ingest_synthetic_hand_dapg_demos(tmp_path: Path, door_rollouts: list[dict]) -> None:
    faked = dict(door_rollouts[0])
    faked["observations"] = door_rollouts[0]["observations"].copy()
    faked["observations"][:, 28] = 1.5  # claims the door was open all along: recorded success, replay failure
    source = write_hand_dapg_pickle(tmp_path / "door-v0_demos.pickle", [door_rollouts[0], faked])
    out = tmp_path / "door.h5"
    summary = ingest_hand_dapg(HandDapgIngestConfig(source, "door", out, image_size=S), progress=False)
    assert (summary.demos, summary.episodes, summary.steps) == (2, 2, 60)
    assert (summary.replay_success, summary.recorded_success, summary.recorded_success_any) == (0, 1, 1)

    env = make_env("door", image_size=S)
    with open_dataset(out, task="door", image_size=S) as reader:
        assert reader.info.expert == "human" and reader.info.env_config == {
            "image_size": S,
            "camera": "vil_camera",
        }
        first, second = reader.load_all()
        for episode, demo in ((first, door_rollouts[0]), (second, faked)):
            np.testing.assert_array_equal(episode.actions, demo["actions"].astype(np.float32))
            # The replay starts from init_state_dict and reproduces the v1 recording (float32 observations).
            recorded = demo["observations"][:, DOOR_QPOS_COLUMNS]
            if episode is first:
                np.testing.assert_allclose(
                    episode.obs[rk.FULL_STATE][:, DOOR_QPOS_COLUMNS], recorded, atol=1e-5
                )
            assert episode.obs[rk.RGB].shape == (30, 1, S, S, 3)
            assert episode.seed in (0, 1) and not episode.success
        assert first.attrs["recorded_success"] is False and second.attrs["recorded_success"] is True
        assert first.attrs["source"] == "door-v0_demos.pickle#0"
        assert first.attrs["replay_max_obs_error"] < 0.02  # v1 reads sites one substep early (envs docstring)
        assert second.attrs["replay_max_obs_error"] > 1.0  # the faked hinge column
        # The stored sim states re-render the stored observations exactly.
        raw = env.unwrapped
        for t in (0, 17, 29):
            raw.set_sim_state(first.sim_states[t])
            obs = raw.get_obs()
            np.testing.assert_array_equal(obs[rk.RGB], first.obs[rk.RGB][t, 0])
            np.testing.assert_array_equal(obs[rk.QPOS], first.obs[rk.QPOS][t])
    env.close()

    only = ingest_hand_dapg(
        HandDapgIngestConfig(
            source, "door", tmp_path / "only.h5", image_size=S, only_successful=True, demos=(1,)
        ),
        progress=False,
    )
    assert (only.demos, only.episodes, only.recorded_success) == (1, 0, 1)
    with pytest.raises(DataError, match="already exists"):
        ingest_hand_dapg(HandDapgIngestConfig(source, "door", out, image_size=S), progress=False)
    with pytest.raises(ConfigError, match="has 2 demos"):
        ingest_hand_dapg(HandDapgIngestConfig(source, "door", tmp_path / "x.h5", demos=(5,)), progress=False)
    with pytest.raises(DataError, match="28-d actions, but hammer has 26"):
        ingest_hand_dapg(HandDapgIngestConfig(source, "hammer", tmp_path / "y.h5"), progress=False)
    with pytest.raises(ConfigError, match="hand_dapg demos are Adroit demos"):
        HandDapgIngestConfig(source, "pick", tmp_path / "z.h5")


def test_an_ingestion_appears_whole_and_a_rerun_with_resume_reports_it(
    tmp_path: Path, door_rollouts: list[dict], monkeypatch: pytest.MonkeyPatch
) -> None:
    source = write_hand_dapg_pickle(tmp_path / "door-v0_demos.pickle", door_rollouts)
    out = tmp_path / "door.h5"
    config = HandDapgIngestConfig(source, "door", out, image_size=S, resume=True)
    # Killed after the first demo: nothing at `out`, no temporary file left, and the rerun starts afresh.
    real = _replay.replay_actions
    calls = []

    def dies_on_the_second(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(ingest_module, "replay_actions", dies_on_the_second)
    with pytest.raises(KeyboardInterrupt):
        ingest_hand_dapg(config, progress=False)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["door-v0_demos.pickle"]
    monkeypatch.setattr(ingest_module, "replay_actions", real)
    first = ingest_hand_dapg(config, progress=False)
    stamp = (out.stat().st_mtime_ns, out.read_bytes())
    again = ingest_hand_dapg(config, progress=False)
    assert (out.stat().st_mtime_ns, out.read_bytes()) == stamp  # reported, not rewritten
    keys = ("task", "demos", "episodes", "steps", "replay_success", "replay_success_any", "recorded_success",
            "recorded_success_any")  # fmt: skip
    assert {k: getattr(again, k) for k in keys} == {k: getattr(first, k) for k in keys}
    assert (first.episodes, first.steps) == (2, 50)
    with pytest.raises(DataError, match="already exists"):
        ingest_hand_dapg(HandDapgIngestConfig(source, "door", out, image_size=S), progress=False)
    with pytest.raises(DataError, match="image size|image_size|holds"):
        ingest_hand_dapg(
            HandDapgIngestConfig(source, "door", out, image_size=S + 8, resume=True), progress=False
        )
    other = write_hand_dapg_pickle(tmp_path / "other.pickle", door_rollouts)
    with pytest.raises(DataError, match="holds another ingestion"):
        ingest_hand_dapg(HandDapgIngestConfig(other, "door", out, image_size=S, resume=True), progress=False)


def test_ingest_real_door_demos(tmp_path: Path, shared_adroit: Path) -> None:
    """Two of the 25 human demos: #23 succeeds as recorded and on replay, #17 does neither (NOTICE.md)."""
    source = shared_adroit / "door-v0_demos.pickle"
    out = tmp_path / "door.h5"
    summary = ingest_hand_dapg(
        HandDapgIngestConfig(source, "door", out, image_size=S, demos=(23, 17)), progress=False
    )
    assert (summary.episodes, summary.replay_success, summary.recorded_success) == (2, 1, 1)
    demos = load_hand_dapg_demos(source)
    with open_dataset(out) as reader:
        assert (
            reader.episode_lengths == (demos[23].length, demos[17].length) == (226, 223)
        )  # past the horizon
        success = [reader.episode_attrs(i)["success"] for i in range(2)]
        recorded = [reader.episode_attrs(i)["recorded_success"] for i in range(2)]
        assert success == recorded == [True, False]
        episode = reader.episode(0)
        # The door starts as recorded; the sparse reward pays 1 once DAPG success holds.
        assert episode.obs[rk.FULL_STATE][0, 28] == pytest.approx(demos[23].observations[0, 28], abs=1e-6)
        assert episode.rewards[-1] == 1.0 and episode.rewards[0] == 0.0


# ----------------------------------------------------------------------------------------------------------
# Minari ingestion.


def test_ingest_minari_state_and_replay_modes(tmp_path: Path, door_rollouts: list[dict]) -> None:
    root = tmp_path / "minari"
    write_minari_door_dataset(root, "test/door/random-v0", door_rollouts, with_states=[True, False])
    out = tmp_path / "door.h5"
    config = MinariIngestConfig("test/door/random-v0", "door", out, image_size=S, datasets_path=root)
    summary = ingest_minari(config, progress=False)
    assert (summary.demos, summary.episodes, summary.steps) == (2, 2, 50)
    assert summary.recorded_success is None  # the second episode has no success infos
    assert os.environ.get("MINARI_DATASETS_PATH") != str(root.resolve())  # restored
    with open_dataset(out, task="door") as reader:
        assert reader.info.expert == "minari:test/door/random-v0"
        modes = [reader.episode_attrs(i)["render_mode"] for i in range(2)]
        assert modes == ["state", "replay"]
        assert reader.episode_attrs(0)["recorded_success"] is False
        for index, rollout in enumerate(door_rollouts):
            episode = reader.episode(index)
            assert episode.seed == rollout["seed"]
            np.testing.assert_allclose(
                episode.obs[rk.FULL_STATE][:, DOOR_QPOS_COLUMNS],
                rollout["observations"][:, DOOR_QPOS_COLUMNS],
                atol=1e-5,
            )
            np.testing.assert_array_equal(
                episode.obs[rk.QPOS], rollout["states"]["qpos"][:-1, :28].astype(np.float32)
            )

    # A dataset folder works as well as an id; a missing id and another task's dataset are refused.
    folder = root / "test" / "door" / "random-v0"
    assert len(load_minari_dataset(folder)) == 2
    with pytest.raises(MissingFileError, match="no Minari dataset 'test/door/absent-v0'"):
        ingest_minari(
            MinariIngestConfig("test/door/absent-v0", "door", tmp_path / "a.h5", datasets_path=root)
        )
    with pytest.raises(DataError, match=r"actions of shape \(28,\), but hammer has \[26\]"):
        ingest_minari(MinariIngestConfig(str(folder), "hammer", tmp_path / "b.h5"), progress=False)
    with pytest.raises(DataError, match="not a Minari dataset folder"):
        load_minari_dataset(tmp_path)
