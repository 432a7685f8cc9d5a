"""Demos as residual transitions (replayed through real Pick envs) and the RLPD-style mixed replay."""

import functools
import json

import numpy as np
import pytest
import torch

from rrlfd.base_policy import BaseOutput
from rrlfd.data import open_dataset
from rrlfd.data.collect import CollectConfig, collect_demos
from rrlfd.data.ingest import HandDapgIngestConfig, ingest_hand_dapg, load_hand_dapg_demos
from rrlfd.envs import get_task
from rrlfd.errors import ConfigError, DataError, MissingFileError
from rrlfd.rl.replay import MixedReplay, ReplayBuffer
from rrlfd.rl.residual import ResidualActionMap, ScriptedBase
from rrlfd.rl.residual.demos import INITIAL_STATE_ATTR, _reset_options, demo_transitions
from tests.data.synthetic import write_dataset

GAMMA = 0.9
HIGH = np.array([2.0, 0.075, 0.075, 0.075], np.float32)
ACTION_MAP = ResidualActionMap(np.array([1.0, 0.03, 0.03, 0.03], np.float32), 0, 1.0, -HIGH, HIGH)
STATE_ONLY = {"image_size": None}
SCRIPTED = functools.partial(ScriptedBase, "pick")
_PROPRIO = ("grip_state", "grip_velocity", "linear_velocity", "tool_position")


class HoldBase:
    """A stateless base that holds still with the gripper open, so every demo action is a residual."""

    stateless = True
    feature_dim = 0
    action_std = np.array([1.0, 0.075, 0.075, 0.075], np.float32)
    env_action = np.array([2.0, 0.0, 0.0, 0.0], np.float32)

    def reset(self, env):
        pass

    def base_outputs(self, obs):
        batch = len(obs["tool_position"])
        env_action = torch.as_tensor(np.tile(self.env_action, (batch, 1)))
        proprio = torch.as_tensor(np.concatenate([obs[k] for k in _PROPRIO], -1), dtype=torch.float32)
        return BaseOutput(
            env_action / torch.as_tensor(self.action_std), env_action, torch.zeros(batch, 0), proprio
        )


@pytest.fixture(scope="module")
def pick_demos(tmp_path_factory):
    """Two scripted Pick demos (seeds 0 and 1, 109 and 126 steps, recorded past their success)."""
    out = tmp_path_factory.mktemp("demos") / "pick.h5"
    collect_demos(CollectConfig(task="pick", episodes=2, out=out, image_size=8, viewpoints=1), progress=False)
    with open_dataset(out) as reader:
        return out, reader.load_all(obs_keys=())


def _replay(path, env_kwargs, make_base=SCRIPTED, n_step=3, **kwargs):
    return demo_transitions("pick", env_kwargs, path, make_base, ACTION_MAP, n_step, GAMMA, **kwargs)


def _ends(lengths):
    """Row index of each episode's last transition (one transition per step, episode after episode)."""
    return np.cumsum(lengths) - 1


def test_the_demo_policy_as_base_gives_zero_residuals_and_every_demo_step(pick_demos):
    path, episodes = pick_demos
    replay = _replay(path, {**STATE_ONLY, "end_on_success": False})
    buffer, lengths = replay.buffer, [e.length for e in episodes]
    assert (replay.episodes, replay.steps, replay.successes, replay.mismatched) == (2, sum(lengths), 2, ())
    assert len(buffer) == buffer.capacity == sum(lengths)  # the adder flushes every episode's last n - 1
    np.testing.assert_array_equal(buffer.a_tm1[: len(buffer)], 0.0)  # the script is the base: nothing to add
    ends = _ends(lengths)
    np.testing.assert_array_equal(buffer.r_t[ends], 1.0)  # sparse success at the last step
    # The demo ran out while the env went on: a truncation, bootstrapping from the last observation.
    np.testing.assert_allclose(buffer.discount_t[ends], GAMMA)
    assert replay.to_dict() == {
        "demo_episodes": 2,
        "demo_steps": sum(lengths),
        "demo_successes": 2,
        "demo_mismatched": 0,
    }


def test_residuals_take_another_base_to_the_demo_actions(pick_demos):
    path, episodes = pick_demos
    buffer = _replay(path, {**STATE_ONLY, "end_on_success": False}, make_base=HoldBase, n_step=1).buffer
    residual = buffer.a_tm1[: len(buffer)]  # [T, D]
    demo_actions = np.concatenate([e.actions for e in episodes])  # [T, D]
    base_env_action = buffer.o_tm1[: len(buffer), :4] * HoldBase.action_std  # [T, D] from the observation
    np.testing.assert_array_equal(base_env_action, np.tile(HoldBase.env_action, (len(buffer), 1)))
    # The critic's bounds ±(high − low) reach every in-bounds action from any base: nothing is clipped away.
    composed = np.stack([ACTION_MAP.compose(HoldBase.env_action, r) for r in residual])
    np.testing.assert_allclose(composed, np.clip(demo_actions, -HIGH, HIGH), atol=1e-6)
    assert np.abs(residual).max() > 1.0  # the residuals are not trivially zero


def test_a_termination_at_success_ends_the_replay_with_discount_zero(pick_demos):
    path, episodes = pick_demos
    replay = _replay(path, STATE_ONLY)  # training envs end on success
    buffer = replay.buffer
    assert replay.successes == 2 and replay.mismatched == ()
    assert len(buffer) == replay.steps < sum(e.length for e in episodes)  # the steps after success are cut
    ends = np.flatnonzero(buffer.discount_t == 0)
    # Only the last n = 3 transitions of each episode reach the terminal step, and it pays 1.
    assert len(ends) == 6 and ends[-1] == len(buffer) - 1
    np.testing.assert_array_equal(buffer.r_t[ends[[2, 5]]], 1.0)
    np.testing.assert_allclose(buffer.r_t[ends[[1, 4]]], GAMMA)
    np.testing.assert_allclose(buffer.r_t[ends[[0, 3]]], GAMMA**2)
    np.testing.assert_allclose(buffer.discount_t[: ends[0]], GAMMA**3)  # full windows before the end


@pytest.mark.parametrize("bootstrap_time_limit", [True, False])
def test_demos_cut_by_the_time_limit_count_as_mismatches(pick_demos, bootstrap_time_limit):
    path, _ = pick_demos
    env_kwargs = {**STATE_ONLY, "max_episode_steps": 20}
    replay = _replay(path, env_kwargs, n_step=1, bootstrap_time_limit=bootstrap_time_limit)
    assert (replay.steps, len(replay.buffer), replay.successes, replay.mismatched) == (40, 40, 0, (0, 1))
    expected = GAMMA if bootstrap_time_limit else 0.0
    np.testing.assert_allclose(replay.buffer.discount_t[_ends([20, 20])], expected)
    one = _replay(path, env_kwargs, n_step=1, max_episodes=1)
    assert (one.episodes, one.steps, one.mismatched) == (1, 20, (0,))


def test_bad_demo_inputs_raise_clear_errors(pick_demos, tmp_path):
    path, _ = pick_demos
    with pytest.raises(MissingFileError, match="no dataset at"):
        _replay(tmp_path / "none.h5", STATE_ONLY)
    with pytest.raises(DataError, match="task 'pick', not 'bowl'"):
        demo_transitions("bowl", STATE_ONLY, path, HoldBase, ACTION_MAP, 1, GAMMA)
    with pytest.raises(ConfigError, match="max_episodes"):
        _replay(path, STATE_ONLY, max_episodes=0)
    door = tmp_path / "door.h5"
    write_dataset(door, "door", [3], image_size=4)  # ingested-like: no initial state, not from a seed
    with pytest.raises(DataError, match=INITIAL_STATE_ATTR):
        demo_transitions("door", {}, door, HoldBase, ACTION_MAP, 1, GAMMA)


def test_adroit_initial_states_come_from_the_episode_attribute(tmp_path):
    spec = get_task("door")
    attrs = {INITIAL_STATE_ATTR: json.dumps({"qpos": [0.0, 1.0], "door_body_pos": [1, 2, 3]})}
    options = _reset_options(spec, attrs, tmp_path / "d.h5", 0)
    np.testing.assert_array_equal(options["initial_state_dict"]["door_body_pos"], [1, 2, 3])
    assert _reset_options(spec, {"source": "collect"}, tmp_path / "d.h5", 0) is None  # seed-reproducible
    assert _reset_options(get_task("pick"), {}, tmp_path / "d.h5", 0) is None


class DoorHold:
    """A stateless Door base whose env action is zero: the residual is the demo action itself."""

    stateless = True
    feature_dim = 0
    action_std = np.ones(28, np.float32)

    def reset(self, env):
        pass

    def base_outputs(self, obs):
        keys = get_task("door").proprio_keys
        proprio = torch.as_tensor(np.concatenate([obs[k] for k in keys], -1), dtype=torch.float32)
        zeros = torch.zeros(len(proprio), 28)
        return BaseOutput(zeros, zeros, torch.zeros(len(proprio), 0), proprio)


def test_ingested_human_door_demos_replay_from_their_stored_initial_state(tmp_path, shared_adroit):
    """Demo mixing on Door: #23 succeeds as recorded and on replay, #17 does neither (data NOTICE.md)."""
    out = tmp_path / "door.h5"
    source = shared_adroit / "door-v0_demos.pickle"
    ingest_hand_dapg(HandDapgIngestConfig(source, "door", out, image_size=8, demos=(23, 17)), progress=False)
    demos = load_hand_dapg_demos(source)
    with open_dataset(out) as reader:
        state = json.loads(reader.episode_attrs(0)[INITIAL_STATE_ATTR])
    np.testing.assert_array_equal(state["qpos"], demos[23].init_state_dict["qpos"])
    high = np.ones(28, np.float32)
    action_map = ResidualActionMap(np.ones(28, np.float32), None, 1.0, -high, high)
    kwargs = {"image_size": None, "max_episode_steps": 300, "end_on_success": True}
    replay = demo_transitions("door", kwargs, out, DoorHold, action_map, 1, GAMMA)
    assert (replay.episodes, replay.successes, replay.mismatched) == (2, 1, ())
    assert replay.steps < demos[23].length + demos[17].length  # the success ends #23's replay early


# ---------------------------------------------------------------------------------------------- MixedReplay


def _buffers(online_rows=10, demo_rows=5, seed=0):
    """Online rows have r_t = 0, 1, ...; demo rows r_t = -1, -2, ... (so each row says where it came from)."""
    online = ReplayBuffer(2, 1, capacity=16, seed=seed)
    demos = ReplayBuffer(2, 1, capacity=demo_rows, seed=seed + 1)
    for i in range(online_rows):
        online.add(np.full(2, i, np.float32), np.zeros(1, np.float32), float(i), 0.9, np.zeros(2, np.float32))
    for i in range(demo_rows):
        demos.add(np.full(2, -i, np.float32), np.ones(1, np.float32), -1.0 - i, 0.0, np.zeros(2, np.float32))
    return online, demos


def _assert_same(batch, other):
    for ours, theirs in zip(batch, other, strict=True):
        np.testing.assert_array_equal(ours.numpy(), theirs.numpy())


@pytest.mark.parametrize("demo_fraction", [0.0, 0.25, 0.3, 0.5, 0.9])
@pytest.mark.parametrize("batch_size", [1, 7, 8, 256])
def test_mixed_replay_draws_round_f_b_demo_rows_after_the_online_ones(demo_fraction, batch_size):
    mixed = MixedReplay(*_buffers(), demo_fraction)
    batch = mixed.sample(batch_size)
    num_demo = round(demo_fraction * batch_size)
    assert batch.o_tm1.shape == (batch_size, 2) and batch.r_t.shape == (batch_size,)
    is_demo = (batch.r_t < 0).numpy()
    assert is_demo.sum() == num_demo and not is_demo[: batch_size - num_demo].any()
    np.testing.assert_array_equal(batch.a_tm1[is_demo].numpy(), 1.0)  # rows stay whole


def test_mixed_replay_stands_in_for_the_online_buffer_and_resumes(tmp_path):
    mixed = MixedReplay(*_buffers(), 0.5)
    mixed.add(np.zeros(2, np.float32), np.zeros(1, np.float32), 10.0, 0.9, np.zeros(2, np.float32))
    rows = {"o_tm1": np.zeros((11, 2)), "a_tm1": np.zeros((11, 1)), "o_t": np.zeros((11, 2))}
    mixed.add_batch(rows | {"r_t": np.arange(11.0) + 11, "discount_t": np.full(11, 0.9)})
    assert (len(mixed), mixed.num_added, mixed.capacity, len(mixed.demos)) == (16, 22, 16, 5)
    twin = MixedReplay(*_buffers(), 0.5)
    twin.load_state_dict(mixed.state_dict())
    for _ in range(3):
        _assert_same(mixed.sample(8), twin.sample(8))  # same seeds, same draws
    mixed.save(tmp_path / "replay.npz")
    expected = [mixed.sample(8) for _ in range(3)]
    resumed = MixedReplay(*_buffers(online_rows=0), 0.5)  # the demo buffer is rebuilt, the rest loaded
    resumed.load(tmp_path / "replay.npz")
    assert (len(resumed), resumed.num_added) == (16, 22)
    for batch in expected:
        _assert_same(resumed.sample(8), batch)


def test_mixed_replay_over_replayed_demos(pick_demos):
    path, _ = pick_demos
    demos = _replay(path, STATE_ONLY, max_episodes=1).buffer
    online = ReplayBuffer(demos.obs_dim, demos.action_dim, capacity=4)
    online.add(np.ones(demos.obs_dim, np.float32), np.ones(4, np.float32), 5.0, 0.9, demos.o_t[0])
    batch = MixedReplay(online, demos, 0.5).sample(8)
    np.testing.assert_array_equal(batch.r_t[:4].numpy(), 5.0)
    assert (batch.r_t[4:] <= 1.0).all()


def test_mixed_replay_errors(tmp_path):
    online, demos = _buffers()
    for bad in (-0.1, 1.0, 1.5, True, float("nan")):
        with pytest.raises(ValueError, match=r"demo_fraction must be in \[0, 1\)"):
            MixedReplay(online, demos, bad)
    with pytest.raises(ValueError, match="demo buffer is empty"):
        MixedReplay(online, ReplayBuffer(2, 1, capacity=4), 0.5)
    with pytest.raises(ValueError, match="obs_dim 3"):
        MixedReplay(online, ReplayBuffer(3, 1, capacity=4), 0.0)
    mixed = MixedReplay(online, demos, 0.5)
    with pytest.raises(DataError, match="no demo sampler state"):
        mixed.load_state_dict(online.state_dict())
    with pytest.raises(DataError, match="saved with 5 demo transitions"):
        MixedReplay(*_buffers(demo_rows=4), 0.5).load_state_dict(mixed.state_dict())
    with pytest.raises(MissingFileError, match="no replay state"):
        mixed.load(tmp_path / "none.npz")
    with pytest.raises(ValueError, match="empty replay buffer"):
        MixedReplay(*_buffers(online_rows=0), 0.5).sample(4)
