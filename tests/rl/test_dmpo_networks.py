"""Networks: TF-style initializers, Acme's LayerNormMLP, the DMPO policy and critic."""

import dataclasses
import math

import pytest
import torch
from torch import nn

import rrlfd.rl.dmpo.networks as dmpo_networks
from rrlfd.nets.init import fans, truncated_normal_, variance_scaling_
from rrlfd.nets.mlp import MLP, LayerNormMLP
from rrlfd.rl.dmpo import DMPO_PRESETS, CategoricalCritic, GaussianPolicy, make_dmpo_networks


def test_variance_scaling_uniform_fan_out_has_the_tf_limit_and_variance():
    torch.manual_seed(0)
    weight = torch.empty(400, 300)  # [out, in]
    assert fans(weight) == (300, 400)
    variance_scaling_(weight, 0.333, mode="fan_out", distribution="uniform")
    limit = math.sqrt(3 * 0.333 / 400)
    assert weight.abs().max() <= limit
    assert weight.abs().max() > 0.99 * limit
    assert weight.var().item() == pytest.approx(0.333 / 400, rel=0.02)


@pytest.mark.parametrize("mode, n", [("fan_in", 300), ("fan_avg", 350)])
def test_variance_scaling_truncated_normal_has_the_requested_variance(mode, n):
    torch.manual_seed(0)
    weight = variance_scaling_(torch.empty(400, 300), 2.0, mode=mode)
    assert weight.var().item() == pytest.approx(2.0 / n, rel=0.03)
    std_before_truncation = math.sqrt(2.0 / n) / 0.87962566103423978
    assert weight.abs().max() <= 2 * std_before_truncation


def test_truncated_normal_is_cut_at_two_std_and_initializers_reject_bad_arguments():
    weight = truncated_normal_(torch.empty(10_000), 0.5, generator=torch.Generator().manual_seed(0))
    assert weight.abs().max() <= 1.0
    with pytest.raises(ValueError, match="positive scale"):
        variance_scaling_(torch.empty(2, 2), 0.0)
    with pytest.raises(ValueError, match="unknown fan mode 'fan_max'"):
        variance_scaling_(torch.empty(2, 2), 1.0, mode="fan_max")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="at least 2 dimensions"):
        fans(torch.empty(3))


def test_layer_norm_mlp_is_linear_layernorm_tanh_then_elu_mlp_without_final_activation():
    torch.manual_seed(0)
    net = LayerNormMLP(5, (8, 7, 3))
    x = torch.randn(4, 5)
    layers = net.hidden.layers
    expected = torch.tanh(nn.functional.layer_norm(net.input_layer(x), (8,), eps=1e-5))
    expected = layers[1](nn.functional.elu(layers[0](expected)))
    torch.testing.assert_close(net(x), expected)
    assert net.norm.eps == 1e-5 and net.output_dim == 3
    for linear in (net.input_layer, *layers):
        assert (linear.bias == 0).all()
        assert linear.weight.abs().max() <= math.sqrt(3 * 0.333 / linear.out_features)
    final = LayerNormMLP(5, (8, 3), activate_final=True)
    assert (final(x * 100) > -1.0).all()  # ELU output


def test_plain_mlp_and_size_errors():
    mlp = MLP(3, (4, 2), activation=torch.relu, activate_final=True)
    assert (mlp(torch.randn(10, 3)) >= 0).all() and mlp.output_dim == 2
    with pytest.raises(ValueError, match=r"positive layer sizes, got \[4, 0\]"):
        MLP(3, (4, 0))
    with pytest.raises(ValueError, match="positive input size"):
        LayerNormMLP(0, (4,))


def test_gaussian_policy_starts_with_mean_zero_and_the_initial_std():
    torch.manual_seed(0)
    policy = GaussianPolicy(12, 4, (32, 32), init_std=0.1, min_std=1e-10)
    mean, std = policy(torch.randn(64, 12))
    assert mean.shape == std.shape == (64, 4)
    assert mean.abs().max() < 1e-2
    torch.testing.assert_close(std, torch.full((64, 4), 0.1), atol=1e-3, rtol=0)
    for head in (policy.mean_head, policy.std_head):
        assert (head.bias == 0).all()
        assert head.weight.std() < 2 * math.sqrt(1e-4 / 32)


def test_critic_clips_actions_to_its_bounds_and_has_atoms():
    torch.manual_seed(0)
    critic = CategoricalCritic(6, 2, (16, 16), 51, -2.0, 2.0, action_low=-1.0, action_high=[0.5, 1.0])
    torch.testing.assert_close(critic.atoms, torch.linspace(-2.0, 2.0, 51))
    obs = torch.randn(3, 6)
    inside = torch.tensor([[-1.0, 0.3], [0.5, 1.0], [0.0, -1.0]])
    outside = torch.tensor([[-7.0, 0.3], [3.0, 9.0], [0.0, -1.5]])
    torch.testing.assert_close(critic(obs, outside), critic(obs, inside))
    assert critic(obs, inside).shape == (3, 51)
    assert critic.mean(critic(obs, inside)).shape == (3,)
    bound = 2 / math.sqrt(16)
    assert critic.head.weight.abs().max() <= bound and (critic.head.bias == 0).all()
    with pytest.raises(ValueError, match="low <= high"):
        CategoricalCritic(6, 2, (16,), 51, 0.0, 1.0, action_low=1.0, action_high=-1.0)


def test_critic_forward_tiled_equals_forward_on_tiled_pairs():
    torch.manual_seed(0)
    critic = CategoricalCritic(10, 3, (32, 32), 51, 0.0, 1.0)
    obs, actions = torch.randn(8, 10), 1.5 * torch.randn(5, 8, 3)  # [B, F], [N, B, D]
    tiled = critic(obs.expand(5, 8, 10).reshape(40, 10), actions.reshape(40, 3)).reshape(5, 8, 51)
    torch.testing.assert_close(critic.forward_tiled(obs, actions), tiled, atol=1e-5, rtol=1e-5)


def test_critic_forward_tiled_in_chunks_equals_one_pass(monkeypatch):
    torch.manual_seed(0)
    critic = CategoricalCritic(10, 3, (32, 32), 51, 0.0, 1.0)
    obs, actions = torch.randn(8, 10), 1.5 * torch.randn(5, 8, 3)  # [B, F], [N, B, D]
    one_pass = critic.forward_tiled(obs, actions)
    # 2 samples per chunk: chunks of 2, 2 and 1 samples.
    monkeypatch.setattr(dmpo_networks, "TILED_CHUNK_ELEMENTS", 2 * 8 * 51)
    obs.requires_grad_(True)
    chunked = critic.forward_tiled(obs, actions)
    torch.testing.assert_close(chunked, one_pass, atol=1e-6, rtol=1e-6)
    chunked.sum().backward()  # gradients flow through the chunks
    assert obs.grad is not None and critic.torso.input_layer.weight.grad is not None


def test_network_outputs_stay_float32_under_bf16_autocast():
    nets = make_dmpo_networks(7, 2, dataclasses.replace(DMPO_PRESETS["paper"], critic_hidden_sizes=(16,)))
    obs = torch.randn(4, 7)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        mean, std = nets.policy(obs)
        logits = nets.critic.forward_tiled(obs, torch.randn(3, 4, 2))
    assert mean.dtype == std.dtype == logits.dtype == torch.float32
    assert logits.shape == (3, 4, 51)
    assert nets.policy.torso.output_dim == 256 and len(nets.critic.torso.hidden or []) == 0
