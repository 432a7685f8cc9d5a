import dataclasses
from pathlib import Path

import pytest

from rrlfd.commands.train_residual import PRESETS
from rrlfd.rl.dmpo.config import DMPO_PRESETS
from rrlfd.rl.residual.config import RESIDUAL_PRESETS


def _args(preset="cpu", **flags):
    return PRESETS[preset].__class__(
        **{**PRESETS[preset].__dict__, "bc": Path("bc"), "out": Path("out"), **flags}
    )


@pytest.mark.parametrize("preset", sorted(RESIDUAL_PRESETS))
def test_each_preset_keeps_its_own_mpo_constants_by_default(preset):
    _, dmpo = _args(preset).configs()
    assert dmpo == RESIDUAL_PRESETS[preset].dmpo


def test_mpo_constants_then_explicit_bounds_override_the_preset():
    _, dmpo = _args(mpo_constants="acme").configs()
    acme = DMPO_PRESETS["acme"]
    assert (dmpo.epsilon_mean, dmpo.init_log_alpha_mean) == (acme.epsilon_mean, acme.init_log_alpha_mean)
    # An explicit bound wins over the named constants.
    _, dmpo = _args(mpo_constants="acme", epsilon_mean=0.02, init_log_temperature=-2.0).configs()
    assert (dmpo.epsilon_mean, dmpo.init_log_temperature) == (0.02, -2.0)
    assert dmpo.init_log_alpha_std == acme.init_log_alpha_std


def test_critic_warmup_flag_reaches_the_learner_config():
    assert _args("fast").configs()[1].critic_warmup_steps == 0  # off unless asked for
    _, dmpo = _args("fast", critic_warmup_steps=1500).configs()
    assert dmpo == dataclasses.replace(RESIDUAL_PRESETS["fast"].dmpo, critic_warmup_steps=1500)


@pytest.mark.parametrize(("flag", "value"), [("n_step", 20), ("discount", 0.995)])
def test_return_flags_reach_the_learner_config(flag, value):
    assert getattr(_args("cpu").configs()[1], flag) == {"n_step": 5, "discount": 0.99}[flag]  # the paper's
    _, dmpo = _args("fast", **{flag: value}).configs()
    assert dmpo == dataclasses.replace(RESIDUAL_PRESETS["fast"].dmpo, **{flag: value})


@pytest.mark.parametrize("preset", ["cpu", "fast"])
@pytest.mark.parametrize(
    ("flag", "paper", "other"),
    [
        ("bootstrap_time_limit", True, False),
        ("visible_state", "robot", "full"),
        ("base_features", True, False),
    ],
)
def test_residual_flags_reach_the_residual_config(preset, flag, paper, other):
    assert getattr(_args(preset).configs()[0], flag) == paper
    residual, _ = _args(preset, **{flag: other}).configs()
    assert residual == dataclasses.replace(RESIDUAL_PRESETS[preset].residual, **{flag: other})
