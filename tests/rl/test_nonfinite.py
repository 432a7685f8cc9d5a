"""Non-finite learner steps: skipped and counted, never applied; too many updates in a row stop the run."""

import dataclasses
import io

import pytest
import torch

from rrlfd.errors import ConfigError, TrainingError
from rrlfd.rl.dmpo import DMPO_PRESETS, DMPOConfig, DMPOLearner, make_dmpo_networks
from rrlfd.rl.optim import adam, step_if_finite
from rrlfd.rl.replay import Transition
from rrlfd.rl.td3 import TD3_PRESETS, TD3Config, TD3Learner, make_td3_networks

OBS_DIM, ACTION_DIM, BATCH = 5, 2, 16
DMPO_CFG = dataclasses.replace(
    DMPO_PRESETS["paper"], policy_hidden_sizes=(16, 16), critic_hidden_sizes=(16, 16), num_samples=4
)
TD3_CFG = TD3_PRESETS["tiny"]
LEARNERS = ["dmpo", "td3"]
METRIC = "opt/nonfinite_steps"
OPTIMIZERS = ("policy_optimizer", "critic_optimizer", "dual_optimizer")
ONLINE = ("policy", "critic", "duals", *OPTIMIZERS)
TARGETS = ("target_policy", "target_critic")
Learner = DMPOLearner | TD3Learner


def make_learner(name: str, max_nonfinite_updates: int = 3, seed: int = 0) -> Learner:
    torch.manual_seed(seed)
    if name == "dmpo":
        cfg = dataclasses.replace(DMPO_CFG, batch_size=BATCH, max_nonfinite_updates=max_nonfinite_updates)
        return DMPOLearner(cfg, make_dmpo_networks(OBS_DIM, ACTION_DIM, cfg), seed=seed)
    cfg = dataclasses.replace(TD3_CFG, batch_size=BATCH, max_nonfinite_updates=max_nonfinite_updates)
    return TD3Learner(cfg, make_td3_networks(OBS_DIM, ACTION_DIM, cfg), seed=seed)


def make_batch(seed: int, nan_obs: bool = False, nan_reward: bool = False) -> Transition:
    gen = torch.Generator().manual_seed(seed)
    batch = Transition(
        o_tm1=torch.randn((BATCH, OBS_DIM), generator=gen),
        a_tm1=torch.randn((BATCH, ACTION_DIM), generator=gen),
        r_t=torch.rand((BATCH,), generator=gen),
        discount_t=torch.full((BATCH,), 0.9),
        o_t=torch.randn((BATCH, OBS_DIM), generator=gen),
    )
    if nan_obs:  # one bad observation feature, at both ends of the transition
        batch.o_tm1[3, 1] = batch.o_t[3, 1] = float("nan")
    if nan_reward:
        batch.r_t[5] = float("nan")
    return batch


def snapshot(learner: Learner, parts: tuple[str, ...]) -> dict[str, torch.Tensor]:
    """Copies of the weights and buffers, and the optimizers' state tensors (Adam's step, exp_avg, ...)."""
    tensors = {}
    for name in parts:
        if not hasattr(learner, name):  # TD3 has no duals
            continue
        part = getattr(learner, name)
        if name in OPTIMIZERS:
            items = {
                f"{i}.{k}": v for i, state in part.state_dict()["state"].items() for k, v in state.items()
            }
        else:
            items = part.state_dict()
        tensors.update({f"{name}.{key}": value.detach().clone() for key, value in items.items()})
    return tensors


def assert_identical(before: dict[str, torch.Tensor], after: dict[str, torch.Tensor]) -> None:
    assert before.keys() == after.keys()
    for name, value in before.items():
        assert torch.equal(value, after[name]), name  # bit for bit (and so nothing non-finite got in)


def changed(before: dict[str, torch.Tensor], after: dict[str, torch.Tensor]) -> bool:
    return any(not torch.equal(value, after[name]) for name, value in before.items())


def steps_in_next_update(learner: Learner) -> int:
    """Optimizer steps the next update takes: DMPO's three; TD3's critic step and every d-th a policy step."""
    if isinstance(learner, DMPOLearner):
        return 3
    return 1 + int((learner.num_steps + 1) % learner.cfg.policy_delay == 0)


# ------------------------------------------------------------------------------------------ skipping


@pytest.mark.parametrize("name", LEARNERS)
def test_a_nan_observation_skips_every_step_and_changes_no_weight_or_optimizer_state(name):
    learner = make_learner(name)
    learner.update(make_batch(0))  # Adam's moments exist from here on
    before, targets_before = snapshot(learner, ONLINE), snapshot(learner, TARGETS)
    for i in (1, 2):  # TD3: a critic-only update, then one with the policy and Polyak steps
        expected = steps_in_next_update(learner)
        metrics = learner.update(make_batch(i, nan_obs=True))
        assert metrics[METRIC].item() == expected
        assert learner.nonfinite.consecutive == i
        assert_identical(before, snapshot(learner, ONLINE))
    for module in (learner.policy, learner.critic):
        assert all(p.grad is None for p in module.parameters())  # the non-finite gradients were dropped
    targets = snapshot(learner, TARGETS)
    if name == "dmpo":  # no hard copy yet (every 100 steps)
        assert_identical(targets_before, targets)
    else:  # the Polyak step of update 2 mixed in the online weights as they were: finite
        for key, value in targets_before.items():
            online = before[key.removeprefix("target_")]
            expected = torch.lerp(value, online, learner.cfg.tau) if value.is_floating_point() else online
            torch.testing.assert_close(targets[key], expected, msg=key)


@pytest.mark.parametrize("name", LEARNERS)
def test_a_nan_reward_skips_only_the_critic_step(name):
    learner = make_learner(name)
    learner.update(make_batch(0))  # TD3: the next update takes the policy step, whose loss ignores r_t
    critic_parts = ("critic", "critic_optimizer")
    critic_before, policy_before = snapshot(learner, critic_parts), snapshot(learner, ("policy",))
    metrics = learner.update(make_batch(1, nan_reward=True))
    assert metrics[METRIC].item() == 1
    assert not torch.isfinite(metrics["loss/critic"])
    assert_identical(critic_before, snapshot(learner, critic_parts))
    assert changed(policy_before, snapshot(learner, ("policy",)))


def test_step_if_finite_drops_an_inf_gradient_of_a_finite_loss():
    weight = torch.nn.Parameter(torch.ones(3))
    optimizer = adam([weight], lr=0.1)
    weight.grad = torch.ones(3)
    assert step_if_finite(optimizer, torch.tensor(1.0), torch.tensor(1.0))
    weight_before = weight.detach().clone()
    state_before = {k: v.clone() for k, v in optimizer.state[weight].items()}
    weight.grad = torch.tensor([1.0, float("inf"), 1.0])
    assert not step_if_finite(optimizer, torch.tensor(1.0), torch.tensor(float("inf")))
    assert weight.grad is None and torch.equal(weight.detach(), weight_before)
    assert all(torch.equal(v, state_before[k]) for k, v in optimizer.state[weight].items())


# ------------------------------------------------------------------------------------------ counting


@pytest.mark.parametrize("name", LEARNERS)
def test_a_finite_batch_after_bad_ones_updates_normally_and_resets_the_count(name):
    learner = make_learner(name)
    learner.update(make_batch(0))
    for i in (1, 2):
        learner.update(make_batch(i, nan_obs=True))
    assert learner.nonfinite.consecutive == 2
    before = snapshot(learner, ("policy", "critic", "critic_optimizer"))
    metrics = learner.update(make_batch(3))
    assert metrics[METRIC].item() == 0
    assert learner.nonfinite.consecutive == 0
    after = snapshot(learner, ("policy", "critic", "critic_optimizer"))
    assert changed(before, after)
    assert all(torch.isfinite(value).all() for value in after.values())


@pytest.mark.parametrize("name", LEARNERS)
def test_max_nonfinite_updates_in_a_row_raise_training_error(name):
    learner = make_learner(name, max_nonfinite_updates=3)
    learner.update(make_batch(0, nan_obs=True))
    learner.update(make_batch(1, nan_obs=True))
    learner.update(make_batch(2))  # a good update in between starts the count again
    learner.update(make_batch(3, nan_obs=True))
    learner.update(make_batch(4, nan_obs=True))
    with pytest.raises(
        TrainingError, match=rf"NaN or inf in 3 updates in a row.*`--{name}\.critic-lr`"
    ) as info:
        learner.update(make_batch(5, nan_obs=True))
    message = str(info.value)
    assert "\n" not in message and "check the rewards and observations" in message
    assert f"`--{name}.max-nonfinite-updates`" in message


@pytest.mark.parametrize("name", LEARNERS)
def test_the_count_is_saved_with_the_learner_state(name):
    learner = make_learner(name, max_nonfinite_updates=3)
    learner.update(make_batch(0))
    learner.update(make_batch(1, nan_obs=True))
    learner.update(make_batch(2, nan_obs=True))
    buffer = io.BytesIO()
    torch.save(learner.state_dict(), buffer)
    buffer.seek(0)
    resumed = make_learner(name, max_nonfinite_updates=3, seed=1)
    resumed.load_state_dict(torch.load(buffer, weights_only=True))
    assert resumed.nonfinite.consecutive == 2
    with pytest.raises(TrainingError, match="3 updates in a row"):
        resumed.update(make_batch(3, nan_obs=True))
    old_state = learner.state_dict()
    del old_state["nonfinite_updates"]  # a state saved before the count existed
    resumed.load_state_dict(old_state)
    assert resumed.nonfinite.consecutive == 0


# ------------------------------------------------------------------------------------------ config


@pytest.mark.parametrize("config", [DMPOConfig, TD3Config])
def test_both_configs_share_the_limit_and_reject_a_limit_below_one(config):
    assert config().max_nonfinite_updates == 100
    with pytest.raises(ConfigError, match="`max_nonfinite_updates` must be at least 1, got 0"):
        config(max_nonfinite_updates=0)
