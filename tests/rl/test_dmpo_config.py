"""DMPOConfig: presets and validation."""

import dataclasses

import pytest

from rrlfd.errors import ConfigError
from rrlfd.rl.dmpo import DMPO_PRESETS, DMPOConfig


def test_presets_differ_only_in_the_four_mpo_constants():
    paper, acme = DMPO_PRESETS["paper"], DMPO_PRESETS["acme"]
    assert (paper.epsilon_mean, paper.init_log_temperature, paper.init_log_alpha_mean) == (1e-3, 1.0, 1.0)
    assert paper.init_log_alpha_std == 10.0
    assert (acme.epsilon_mean, acme.init_log_temperature, acme.init_log_alpha_mean) == (2.5e-3, 10.0, 10.0)
    assert acme.init_log_alpha_std == 1000.0
    for cfg in (paper, acme):
        assert (cfg.epsilon, cfg.epsilon_std, cfg.epsilon_penalty) == (0.1, 1e-6, 1e-3)
    differing = {
        f.name for f in dataclasses.fields(DMPOConfig) if getattr(paper, f.name) != getattr(acme, f.name)
    }
    assert differing == {"epsilon_mean", "init_log_temperature", "init_log_alpha_mean", "init_log_alpha_std"}


def test_acme_schedule_defaults():
    cfg = DMPOConfig()
    assert cfg.min_observations == 1000 and cfg.observations_per_step == 8.0
    assert (cfg.n_step, cfg.discount, cfg.num_samples, cfg.target_update_period) == (5, 0.99, 20, 100)
    assert (cfg.policy_lr, cfg.critic_lr, cfg.dual_lr, cfg.max_grad_norm) == (1e-4, 1e-4, 1e-2, 40.0)
    assert DMPOConfig(batch_size=2048, samples_per_insert=32.0).min_observations == 2048
    assert not cfg.use_bf16 and not cfg.compile  # both opt-in: bf16 needs native support, compile warms up


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("num_samples", 0, "`num_samples` must be at least 1, got 0"),
        ("epsilon_mean", 0.0, "`epsilon_mean` must be > 0, got 0.0"),
        ("vmax", -1.0, "`vmin` must be below `vmax`, got vmin=0.0 and vmax=-1.0"),
        ("critic_hidden_sizes", (), r"`critic_hidden_sizes` must be a non-empty list .* got \[\]"),
        ("discount", 1.5, r"`discount` must be in \(0, 1\], got 1.5"),
        ("max_grad_norm", -1.0, "`max_grad_norm` must be > 0 or None"),
        ("samples_per_insert", 0.0, "`samples_per_insert` must be > 0"),
        ("policy_init_std", 0.0, "`policy_init_std` must be > 0"),
    ],
)
def test_invalid_fields_raise_config_error_naming_the_value(field, value, message):
    with pytest.raises(ConfigError, match=message):
        dataclasses.replace(DMPOConfig(), **{field: value})


def test_config_is_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        DMPOConfig().num_samples = 3  # type: ignore[misc]
