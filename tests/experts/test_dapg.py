"""The DAPG/mjrl policy loader: the shared hand_dapg experts, a synthetic pickle, and refused pickles."""

import importlib.util
import os
import pickle
import sys
import types
from collections import OrderedDict
from pathlib import Path

import numpy as np
import pytest
import torch

from rrlfd import keys as rk
from rrlfd.envs import make_env, run_episode
from rrlfd.errors import DataError, MissingFileError
from rrlfd.experts import make_expert
from rrlfd.experts.dapg import load_dapg_policy, read_dapg_network

# Episodes per task in the suite (benchmarks/adroit_env_speed.md has 100 per task). The pen expert solves
# about 3 in 4 pen episodes on the v1 env with MuJoCo 4 (7 of seeds 0-9), the others every episode tried.
_BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"

_EPISODES = {"door": 3, "hammer": 3, "relocate": 3, "pen": 10}
_MIN_SUCCESSES = {"door": 3, "hammer": 3, "relocate": 3, "pen": 6}


@pytest.mark.parametrize("task", list(_EPISODES))
def test_hand_dapg_experts_solve_their_tasks(shared_adroit, task):
    policy = make_expert(task, shared_adroit / f"{task}-v0.pickle")
    env = make_env(task, image_size=None)
    results = [run_episode(env, policy, seed) for seed in range(_EPISODES[task])]
    assert sum(r.success for r in results) >= _MIN_SUCCESSES[task]
    assert all(r.length == env.spec.max_episode_steps for r in results)


def test_hand_dapg_network_layout(shared_adroit):
    network = read_dapg_network(shared_adroit / "pen-v0.pickle")
    assert network.layer_sizes == (45, 64, 64, 24)
    assert network.activations == ("tanh", "tanh", "none")


class _Nonlinearity:
    """Pickles as old torch's ``getattr(torch._C._VariableFunctions, "tanh")`` (after the rewrite below)."""

    def __reduce__(self):
        return getattr, (_FakeVariableFunctions, "tanh")


class _FakeVariableFunctions:
    pass


def _no_backend():
    return None


class _Backend:
    def __reduce__(self):
        return _no_backend, ()


# Globals the synthetic pickle names through this test module, renamed to what the 2018 pickles name.
_RENAMES = {
    f"{__name__}\n_FakeVariableFunctions\n": "torch._C\n_VariableFunctions\n",
    f"{__name__}\n_no_backend\n": "torch.nn.backends.thnn\n_get_thnn_function_backend\n",
    "numpy._core.multiarray\n": "numpy.core.multiarray\n",
}


def _linear(n_in, n_out, rng):
    layer = torch.nn.Linear(n_in, n_out)
    with torch.no_grad():
        layer.weight.copy_(torch.as_tensor(rng.normal(size=(n_out, n_in)), dtype=torch.float32))
        layer.bias.copy_(torch.as_tensor(rng.normal(size=n_out), dtype=torch.float32))
    layer.__dict__.pop("_non_persistent_buffers_set")  # a set (newer torch) would need builtins.set
    return layer


def _write_synthetic_pickle(path, sizes, rng):
    """Write an mjrl Gaussian MLP pickle as hand_dapg's, with fake mjrl classes in sys.modules meanwhile."""
    fake = {name: types.ModuleType(name) for name in ("mjrl", "mjrl.policies", "mjrl.utils")}
    fake["mjrl.policies.gaussian_mlp"] = gaussian_mlp = types.ModuleType("mjrl.policies.gaussian_mlp")
    fake["mjrl.utils.fc_network"] = fc_network = types.ModuleType("mjrl.utils.fc_network")
    gaussian_mlp.MLP = type("MLP", (), {"__module__": "mjrl.policies.gaussian_mlp"})
    fc_network.FCNetwork = type("FCNetwork", (), {"__module__": "mjrl.utils.fc_network"})
    sys.modules.update(fake)
    try:
        layers = torch.nn.ModuleList(_linear(a, b, rng) for a, b in zip(sizes[:-1], sizes[1:], strict=True))
        layers.__dict__.pop("_non_persistent_buffers_set")
        net = fc_network.FCNetwork()
        net.__dict__.update(
            _backend=_Backend(),
            _parameters=OrderedDict(),
            _modules=OrderedDict(fc_layers=layers),
            training=True,
            layer_sizes=tuple(sizes),
            in_shift=torch.as_tensor(rng.normal(size=sizes[0]), dtype=torch.float32),
            in_scale=torch.as_tensor(rng.uniform(0.5, 2, size=sizes[0]), dtype=torch.float32),
            out_shift=torch.as_tensor(rng.normal(size=sizes[-1]), dtype=torch.float32),
            out_scale=torch.full((sizes[-1],), 3.0),  # large enough that some actions get clipped
            nonlinearity=_Nonlinearity(),
        )
        policy = gaussian_mlp.MLP()
        policy.__dict__.update(
            model=net, log_std=torch.zeros(sizes[-1]), log_std_val=np.zeros(sizes[-1]), d=np.int64(7)
        )
        data = pickle.dumps(policy, protocol=3)
    finally:
        for name in fake:
            del sys.modules[name]
    for old, new in _RENAMES.items():
        data = data.replace(b"c" + old.encode(), b"c" + new.encode())
    path.write_bytes(data)
    return net


def test_synthetic_pickle_loads_without_mjrl(tmp_path):
    rng = np.random.default_rng(0)
    sizes = [39, 16, 8, 28]
    net = _write_synthetic_pickle(tmp_path / "door-v0.pickle", sizes, rng)
    assert "mjrl" not in sys.modules
    policy = load_dapg_policy(tmp_path / "door-v0.pickle")
    assert policy.network.layer_sizes == tuple(sizes)
    (w0, b0), (w1, b1), (w2, b2) = [(layer.weight, layer.bias) for layer in net._modules["fc_layers"]]
    for _ in range(5):
        obs = rng.normal(size=sizes[0]).astype(np.float32)
        x = (torch.as_tensor(obs) - net.in_shift) / (net.in_scale + 1e-8)  # mjrl FCNetwork.forward
        x = torch.tanh(x @ w0.T + b0)
        x = torch.tanh(x @ w1.T + b1)
        expected = ((x @ w2.T + b2) * net.out_scale + net.out_shift).detach().numpy()
        action = policy.act({rk.FULL_STATE: obs})
        assert action.dtype == np.float32 and action.shape == (28,)
        np.testing.assert_allclose(action, np.clip(expected, -1, 1), atol=1e-5)
    assert np.abs(expected).max() > 1  # the clip was exercised
    # The same file through the expert entry point, checked against the task's sizes.
    assert make_expert("door", tmp_path / "door-v0.pickle").network.layer_sizes == tuple(sizes)
    with pytest.raises(DataError, match="maps 39 inputs to 28 actions, but hammer has a 46-d full_state"):
        make_expert("hammer", tmp_path / "door-v0.pickle")


class _Evil:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def test_forbidden_global_is_refused(tmp_path):
    marker = tmp_path / "ran"
    path = tmp_path / "evil.pickle"
    path.write_bytes(pickle.dumps(_Evil(marker), protocol=3))
    with pytest.raises(DataError, match=rf"refusing to unpickle the global {os.system.__module__}\.system"):
        read_dapg_network(path)
    assert not marker.exists()


def test_forbidden_getattr_is_refused(tmp_path):
    class Sneaky:
        def __reduce__(self):
            return getattr, (OrderedDict, "fromkeys")

    path = tmp_path / "sneaky.pickle"
    path.write_bytes(pickle.dumps(Sneaky(), protocol=3))
    with pytest.raises(DataError, match="refusing getattr"):
        read_dapg_network(path)


def test_files_that_are_not_policies(tmp_path):
    with pytest.raises(MissingFileError, match="does not exist"):
        read_dapg_network(tmp_path / "absent.pickle")
    (tmp_path / "dict.pickle").write_bytes(pickle.dumps(OrderedDict(a=1), protocol=3))
    with pytest.raises(DataError, match="does not hold an mjrl Gaussian MLP policy"):
        read_dapg_network(tmp_path / "dict.pickle")
    (tmp_path / "junk.pickle").write_bytes(b"not a pickle at all")
    with pytest.raises(DataError, match="is not a readable DAPG policy pickle"):
        read_dapg_network(tmp_path / "junk.pickle")


def test_hammer_strikes_reads_the_experts_grip_and_nail(shared_adroit):
    spec = importlib.util.spec_from_file_location("hammer_strikes", _BENCHMARKS / "hammer_strikes.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    result = module.measure("expert", 1, shared_adroit / "hammer-v0.pickle")
    assert result["success"] == 1.0 and result["nail_moved"] == 1
    assert result["nail_to_goal_min"] < 0.01 < result["nail_to_goal_start"]  # driven from its start
    assert result["grip_held"] < 0.05 and result["hammer_height_max"] > result["head_to_nail_min"]
