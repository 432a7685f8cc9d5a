"""DMPOLearner: update order and metrics, resuming, target copies, clipping, bf16, devices."""

import dataclasses
import io
import math

import pytest
import torch

from rrlfd.errors import ConfigError, DataError
from rrlfd.rl.dmpo import DMPO_PRESETS, DMPOLearner, make_dmpo_networks
from rrlfd.rl.loop import DMPOActor
from rrlfd.rl.replay import Transition

OBS_DIM, ACTION_DIM, BATCH = 6, 2, 16
CFG = dataclasses.replace(
    DMPO_PRESETS["paper"],
    policy_hidden_sizes=(16, 16),
    critic_hidden_sizes=(16, 16),
    num_samples=4,
    batch_size=BATCH,
    policy_lr=1e-3,
    critic_lr=1e-3,
)
DEVICES = [
    "cpu",
    pytest.param("cuda", marks=pytest.mark.skipif(not torch.cuda.is_available(), reason="no GPU")),
]


def make_learner(cfg=CFG, seed=0, device="cpu") -> DMPOLearner:
    torch.manual_seed(seed)
    return DMPOLearner(cfg, make_dmpo_networks(OBS_DIM, ACTION_DIM, cfg), device=device, seed=seed)


def make_batch(seed: int, batch_size: int = BATCH) -> Transition:
    gen = torch.Generator().manual_seed(seed)
    return Transition(
        o_tm1=torch.randn((batch_size, OBS_DIM), generator=gen),
        a_tm1=1.5 * torch.randn((batch_size, ACTION_DIM), generator=gen),
        r_t=torch.rand((batch_size,), generator=gen),
        discount_t=0.95 * (torch.rand((batch_size,), generator=gen) > 0.2).float(),
        o_t=torch.randn((batch_size, OBS_DIM), generator=gen),
    )


def flat_params(module: torch.nn.Module) -> torch.Tensor:
    return torch.cat([p.detach().reshape(-1).cpu() for p in module.parameters()])


@pytest.mark.parametrize("device", DEVICES)
def test_update_returns_namespaced_detached_scalars_and_trains_everything(device):
    learner = make_learner(device=device)
    before = {name: flat_params(m) for name, m in [("policy", learner.policy), ("critic", learner.critic)]}
    duals_before = flat_params(learner.duals)
    metrics = learner.update(make_batch(0))
    for name in ["loss/critic", "loss/policy", "loss/temperature", "loss/penalty_temperature", "loss/alpha"]:
        assert name in metrics
    for name in ["dual/temperature", "dual/alpha_mean", "dual/alpha_std", "dual/penalty_temperature"]:
        assert name in metrics
    for name in ["kl/mean_rel", "kl/std_rel", "kl/q_rel", "policy/std_mean", "q/mean"]:
        assert name in metrics
    assert "opt/grad_norm_critic" in metrics and "opt/grad_norm_policy" in metrics
    for name, value in metrics.items():
        assert isinstance(value, torch.Tensor) and value.dim() == 0 and not value.requires_grad, name
        assert value.device.type == device and math.isfinite(value.item()), name
    assert not torch.equal(flat_params(learner.policy), before["policy"])
    assert not torch.equal(flat_params(learner.critic), before["critic"])
    assert not torch.equal(flat_params(learner.duals), duals_before)
    assert learner.num_steps == 1
    # The policy was evaluated at o_t with the initial std 0.1 (the paper setting).
    assert metrics["policy/std_mean"].item() == pytest.approx(0.1, abs=1e-3)


def test_state_dict_round_trip_gives_identical_next_updates():
    learner = make_learner(seed=0)
    for i in range(3):
        learner.update(make_batch(i))
    buffer = io.BytesIO()
    torch.save(learner.state_dict(), buffer)
    buffer.seek(0)
    resumed = make_learner(seed=123)  # other weights, other generator
    resumed.load_state_dict(torch.load(buffer, weights_only=True))
    assert resumed.num_steps == 3
    for i in range(3, 5):
        expected, actual = learner.update(make_batch(i)), resumed.update(make_batch(i))
        for name in expected:
            torch.testing.assert_close(actual[name], expected[name], rtol=0, atol=0, msg=name)
    for a, b in zip(
        learner.state_dict()["critic"].values(), resumed.state_dict()["critic"].values(), strict=True
    ):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    torch.testing.assert_close(flat_params(learner.target_policy), flat_params(resumed.target_policy))
    torch.testing.assert_close(flat_params(learner.duals), flat_params(resumed.duals))


def test_load_state_dict_rejects_other_network_sizes_and_versions():
    state = make_learner().state_dict()
    other = DMPOLearner(CFG, make_dmpo_networks(OBS_DIM + 1, ACTION_DIM, CFG))
    with pytest.raises(DataError, match="does not fit these networks"):
        other.load_state_dict(state)
    with pytest.raises(DataError, match="format version 0"):
        make_learner().load_state_dict({**state, "version": 0})


def test_targets_are_hard_copies_every_period_starting_at_step_zero():
    learner = make_learner(dataclasses.replace(CFG, target_update_period=3))
    synced = [torch.equal(flat_params(learner.target_policy), flat_params(learner.policy))]
    online_history = [flat_params(learner.critic)]
    target_history = []
    for i in range(7):
        target_history.append(flat_params(learner.target_critic))  # the targets step i uses
        learner.update(make_batch(i))
        online_history.append(flat_params(learner.critic))
        synced.append(
            torch.equal(flat_params(learner.target_policy), flat_params(learner.policy))
            and torch.equal(flat_params(learner.target_critic), flat_params(learner.critic))
        )
    assert synced == [True, False, False, True, False, False, True, False]
    # Acme: step k uses the online weights as they were at the start of step 3 * (k // 3).
    for k, target in enumerate(target_history):
        torch.testing.assert_close(target, online_history[3 * (k // 3)], rtol=0, atol=0)
    assert all(not p.requires_grad for p in learner.target_critic.parameters())


def test_critic_warmup_holds_the_policy_and_duals_then_lets_them_learn():
    learner = make_learner(dataclasses.replace(CFG, critic_warmup_steps=2))
    policy, duals = flat_params(learner.policy), flat_params(learner.duals)
    for i in range(2):
        critic = flat_params(learner.critic)
        metrics = learner.update(make_batch(i))
        assert not torch.equal(flat_params(learner.critic), critic)  # the critic fits from the first step
        assert "opt/grad_norm_policy" not in metrics and "loss/policy" in metrics  # the loss is still logged
    assert torch.equal(flat_params(learner.policy), policy) and torch.equal(flat_params(learner.duals), duals)
    learner.update(make_batch(2))
    assert not torch.equal(flat_params(learner.policy), policy)
    assert not torch.equal(flat_params(learner.duals), duals)
    with pytest.raises(ConfigError, match="`critic_warmup_steps` must be >= 0, got -1"):
        dataclasses.replace(CFG, critic_warmup_steps=-1)


def test_gradient_clipping_bounds_policy_and_critic_but_not_the_duals():
    learner = make_learner(dataclasses.replace(CFG, max_grad_norm=1e-3))
    metrics = learner.update(make_batch(0))
    for module, name in [(learner.critic, "opt/grad_norm_critic"), (learner.policy, "opt/grad_norm_policy")]:
        clipped = torch.linalg.vector_norm(torch.stack([p.grad.norm() for p in module.parameters()]))
        assert metrics[name].item() > 1e-2  # the raw norm, logged before clipping
        assert clipped.item() == pytest.approx(1e-3, rel=1e-4)
    dual_norm = torch.linalg.vector_norm(torch.stack([p.grad.norm() for p in learner.duals.parameters()]))
    assert dual_norm.item() > 1e-2
    unclipped = make_learner(dataclasses.replace(CFG, max_grad_norm=None))
    metrics = unclipped.update(make_batch(0))
    raw = torch.linalg.vector_norm(torch.stack([p.grad.norm() for p in unclipped.critic.parameters()]))
    torch.testing.assert_close(metrics["opt/grad_norm_critic"], raw)


def test_bf16_update_runs_and_stays_close_to_float32():
    fp32, bf16 = make_learner(), make_learner(dataclasses.replace(CFG, use_bf16=True))
    batch = make_batch(0)
    expected, metrics = fp32.update(batch), bf16.update(batch)
    for name, value in metrics.items():
        assert value.dtype == torch.float32 and math.isfinite(value.item()), name
    assert metrics["loss/critic"].item() == pytest.approx(expected["loss/critic"].item(), rel=0.05)
    assert bf16.duals.log_temperature.dtype == torch.float32
    assert not torch.equal(flat_params(bf16.critic), flat_params(fp32.critic))  # it really ran in bf16


def test_policy_state_is_a_cpu_copy_an_actor_can_load():
    learner = make_learner()
    actor = DMPOActor(learner.policy, seed=0)
    assert actor.policy is not learner.policy and all(p.requires_grad for p in learner.policy.parameters())
    learner.update(make_batch(0))
    obs = make_batch(1).o_t[0].numpy()
    stale = actor.select_action(obs, deterministic=True)
    state = learner.policy_state()
    assert all(t.device.type == "cpu" for t in state.values())
    actor.update_weights(state)
    assert not (actor.select_action(obs, deterministic=True) == stale).all()
    expected = learner.policy(torch.as_tensor(obs)[None])[0][0].detach().numpy()
    torch.testing.assert_close(
        torch.from_numpy(actor.select_action(obs, deterministic=True)), torch.from_numpy(expected)
    )
    next(iter(state.values())).add_(1.0)  # a copy: the learner is unaffected
    assert not torch.equal(next(iter(state.values())), next(iter(learner.policy.state_dict().values())))


def test_update_checks_the_batch_shapes():
    learner = make_learner()
    batch = make_batch(0)
    with pytest.raises(ValueError, match=r"batch o_t: expected shape \[16, 6\], got \[16, 5\]"):
        learner.update(batch._replace(o_t=batch.o_t[:, :5]))
    with pytest.raises(ValueError, match="batch r_t"):
        learner.update(batch._replace(r_t=batch.r_t[:, None]))


def test_policy_loss_and_bootstrap_use_the_next_observation_and_the_critic_loss_the_current_one():
    learner = make_learner()
    seen: dict[str, list[torch.Tensor]] = {
        "policy": [],
        "target_policy": [],
        "critic": [],
        "target_critic": [],
    }
    for name in seen:
        module = getattr(learner, name)
        module.register_forward_hook(lambda _m, args, _out, name=name: seen[name].append(args[0]))
    learner.target_critic.forward_tiled = lambda obs, actions, f=learner.target_critic.forward_tiled: (
        seen["target_critic"].append(obs) or f(obs, actions)
    )
    batch = make_batch(0)
    learner.update(batch)
    for name, expected in [
        ("policy", batch.o_t),  # Acme TF DMPO quirk: the MPO loss is taken at the next observation
        ("target_policy", batch.o_t),
        ("target_critic", batch.o_t),
        ("critic", batch.o_tm1),
    ]:
        assert len(seen[name]) == 1, name
        torch.testing.assert_close(seen[name][0], expected, rtol=0, atol=0, msg=name)


def _compile_works() -> bool:
    """Whether torch.compile (inductor, with a C++ compiler on the CPU) can build a kernel here."""
    try:
        return bool(torch.compile(lambda x: x + 1.0, dynamic=False)(torch.zeros(2)).eq(1.0).all())
    except Exception:  # no compiler, or a Python that dynamo does not support
        return False


@pytest.mark.slow  # compiling the three graphs and two backward graphs takes about a minute on 2 cores
def test_compiled_update_matches_the_eager_one():
    if not _compile_works():
        pytest.skip("torch.compile is unavailable")
    eager, compiled = make_learner(), make_learner(dataclasses.replace(CFG, compile=True))
    for i in range(2):
        expected, metrics = eager.update(make_batch(i)), compiled.update(make_batch(i))
        assert metrics.keys() == expected.keys()
        for name, value in metrics.items():
            torch.testing.assert_close(value, expected[name], rtol=1e-4, atol=1e-6, msg=name)
    for name in ("policy", "critic", "target_policy", "target_critic", "duals"):
        params, expected = flat_params(getattr(compiled, name)), flat_params(getattr(eager, name))
        torch.testing.assert_close(params, expected, rtol=1e-5, atol=1e-6, msg=name)
