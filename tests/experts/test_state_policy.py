"""rrlfd state-policy checkpoints: the MLP, the save/load round trip, dispatch by file type, user errors."""

import json

import numpy as np
import pytest
import torch

from rrlfd import keys as rk
from rrlfd.envs import make_env
from rrlfd.errors import DataError, MissingFileError
from rrlfd.experts import load_state_expert, make_expert
from rrlfd.experts.dapg import load_dapg_policy, read_dapg_network
from rrlfd.experts.state_policy import (
    STATE_POLICY_FORMAT,
    StateMLP,
    StatePolicy,
    load_state_policy,
    save_state_policy,
)


def _dmpo_like_network(seed=0, obs_dim=39, action_dim=28):
    """Linear -> LayerNorm -> tanh -> Linear -> ELU -> Linear -> ELU -> mean head, as an Acme DMPO policy."""
    torch.manual_seed(seed)
    network = StateMLP(
        [obs_dim, 32, 16, 16, action_dim],
        ["tanh", "elu", "elu", "none"],
        layer_norm_first=True,
        obs_mean=np.linspace(-1, 1, obs_dim),
        obs_std=np.linspace(0.5, 2, obs_dim),
    )
    with torch.no_grad():
        network.layer_norm.weight.uniform_(0.5, 1.5)
        network.layer_norm.bias.uniform_(-0.2, 0.2)
        network.linears[-1].weight.mul_(10)  # some actions beyond [-1, 1]
    return network


def test_network_computes_its_documented_function():
    network = _dmpo_like_network()
    obs = torch.randn(4, 39)
    x = (obs - network.obs_mean) / network.obs_std
    x = torch.tanh(
        torch.nn.functional.layer_norm(
            network.linears[0](x), (32,), network.layer_norm.weight, network.layer_norm.bias, eps=1e-5
        )
    )
    x = torch.nn.functional.elu(network.linears[1](x))
    x = torch.nn.functional.elu(network.linears[2](x))
    torch.testing.assert_close(network(obs), network.linears[3](x))


def test_save_load_round_trip(tmp_path):
    network = _dmpo_like_network()
    weights = save_state_policy(tmp_path / "door_policy", network, task="door", source="unit test")
    assert weights == tmp_path / "door_policy.safetensors" and weights.is_file()
    meta = json.loads((tmp_path / "door_policy.json").read_text())
    assert meta["format"] == STATE_POLICY_FORMAT and meta["version"] == 1 and meta["task"] == "door"
    assert meta["obs_key"] == rk.FULL_STATE and meta["layer_sizes"] == [39, 32, 16, 16, 28]
    assert meta["activations"] == ["tanh", "elu", "elu", "none"] and meta["layer_norm_first"] is True
    assert len(meta["obs_mean"]) == 39 and meta["action_scale"] is None
    original = StatePolicy(network)
    rng = np.random.default_rng(0)
    observations = [{rk.FULL_STATE: rng.normal(size=39).astype(np.float32)} for _ in range(8)]
    for path in ("door_policy", "door_policy.safetensors", "door_policy.json"):
        loaded = load_state_expert(tmp_path / path, "door")
        for obs in observations:
            np.testing.assert_array_equal(loaded.act(obs), original.act(obs))
    actions = np.stack([original.act(obs) for obs in observations])
    assert actions.dtype == np.float32 and np.abs(actions).max() == 1.0  # clipped to the action space


def test_dapg_policy_converts_to_a_checkpoint(shared_adroit, tmp_path):
    dapg = load_dapg_policy(shared_adroit / "door-v0.pickle")
    save_state_policy(tmp_path / "door", read_dapg_network(shared_adroit / "door-v0.pickle"), task="door")
    converted = make_expert("door", tmp_path / "door.safetensors")
    env = make_env("door", image_size=None)
    obs, _ = env.reset(seed=0)
    for _ in range(20):
        action = dapg.act(obs)
        np.testing.assert_array_equal(converted.act(obs), action)
        obs, *_ = env.step(action)


def test_wrong_task_or_sizes(tmp_path):
    save_state_policy(tmp_path / "door", _dmpo_like_network(), task="door")
    with pytest.raises(DataError, match="is a policy for task 'door', not 'relocate'; pass the right file"):
        load_state_expert(tmp_path / "door.safetensors", "relocate")
    meta_path = tmp_path / "door.json"
    meta = json.loads(meta_path.read_text())
    meta_path.write_text(json.dumps({**meta, "task": "hammer"}))
    with pytest.raises(DataError, match="maps 39 inputs to 28 actions, but hammer has a 46-d full_state"):
        load_state_expert(tmp_path / "door", "hammer")
    with pytest.raises(DataError, match="maps 40 inputs to 28 actions, but door has a 39-d"):
        save_state_policy(tmp_path / "bad", _dmpo_like_network(obs_dim=40), task="door")
    meta_path.write_text(json.dumps({**meta, "layer_sizes": [39, 32, 8, 16, 28]}))
    with pytest.raises(DataError, match="the weights do not match the described network"):
        load_state_expert(tmp_path / "door", "door")
    meta_path.write_text(json.dumps({**meta, "format": "something-else"}))
    with pytest.raises(DataError, match="is not an rrlfd state policy"):
        load_state_policy(tmp_path / "door", "door")
    meta_path.write_text(json.dumps({**meta, "version": 2}))
    with pytest.raises(DataError, match="is state-policy version 2; this rrlfd reads version 1"):
        load_state_policy(tmp_path / "door", "door")


def test_missing_files(tmp_path):
    for name in ("absent.pickle", "absent.safetensors", "absent"):
        with pytest.raises(MissingFileError):
            load_state_expert(tmp_path / name, "door")
    save_state_policy(tmp_path / "half", _dmpo_like_network(), task="door")
    (tmp_path / "half.safetensors").unlink()
    with pytest.raises(MissingFileError, match="half.safetensors does not exist"):
        load_state_expert(tmp_path / "half.json", "door")
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(DataError, match="cannot tell what kind of policy"):
        load_state_expert(tmp_path / "notes.txt", "door")


def test_network_argument_errors():
    with pytest.raises(ValueError, match="one entry per Linear layer"):
        StateMLP([39, 8, 28], ["tanh"])
    with pytest.raises(ValueError, match="unknown activations"):
        StateMLP([39, 8, 28], ["tanh", "gelu"])
    with pytest.raises(ValueError, match="`obs_mean` and `obs_std` must be given together"):
        StateMLP([39, 28], ["none"], obs_mean=np.zeros(39))
    with pytest.raises(ValueError, match=r"`obs_std` must have shape \[39\]"):
        StateMLP([39, 28], ["none"], obs_mean=np.zeros(39), obs_std=np.ones(3))
    policy = StatePolicy(StateMLP([39, 28], ["none"]))
    with pytest.raises(ValueError, match=r"observation 'full_state': expected shape \[39\], got \[46\]"):
        policy.act({rk.FULL_STATE: np.zeros(46, dtype=np.float32)})
