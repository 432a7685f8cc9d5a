"""SimulatedBf16: bf16 autocast's roundings on fp32 kernels, checked against real bf16 autocast on the CPU."""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from pathlib import Path

import pytest
import torch
from torch import Tensor

from rrlfd.bc import train_bc
from rrlfd.bc.bf16_simulation import SimulatedBf16, round_to_bf16
from rrlfd.bc.loss import bc_loss
from rrlfd.bc.network import BCNetwork
from rrlfd.errors import ConfigError
from rrlfd.runs import read_yaml
from tests.bc.test_trainer import tiny

PROPRIO, ACTIONS, SIZE, BATCH = 8, 20, 32, 4


def is_bf16_exact(x: Tensor) -> bool:
    return bool((x == x.to(torch.bfloat16).to(torch.float32)).all())


def relative(a: Tensor, b: Tensor) -> float:
    return float((a - b).norm() / b.norm())


@pytest.fixture(scope="module")
def net_and_batch() -> tuple[BCNetwork, dict[str, Tensor]]:
    torch.manual_seed(0)
    net = BCNetwork("resnet18_narrow", 3, PROPRIO, ACTIONS, gripper_index=0)
    batch = {
        "image": torch.rand(BATCH, 3, SIZE, SIZE) * 2 - 1,
        "proprio": torch.randn(BATCH, PROPRIO),
        "target": torch.randn(BATCH, net.num_offsets, net.continuous_dim),
        "labels": torch.randint(0, 2, (BATCH, net.num_offsets)),
    }
    return net, batch


def forward_backward(
    net: BCNetwork, batch: dict[str, Tensor], precision: Callable[[], contextlib.AbstractContextManager]
) -> tuple[Tensor, Tensor]:
    """The head's raw output and the flat parameter gradient of one training step (eval-mode BN)."""
    net.zero_grad(set_to_none=True)
    with precision():
        output = net(batch["image"], batch["proprio"])
    loss, _ = bc_loss(output, batch["target"], batch["labels"])
    loss.backward()
    raw = torch.cat([t.float().flatten() for t in output if isinstance(t, Tensor)])
    grads = torch.cat([p.grad.flatten() for p in net.parameters() if p.grad is not None])
    return raw.detach(), grads


def test_rounds_every_activation_and_leaves_others_alone() -> None:
    x = torch.randn(64, 16)
    assert is_bf16_exact(round_to_bf16(x)) and not is_bf16_exact(x)
    assert round_to_bf16(torch.arange(3)).dtype == torch.int64  # integers pass through
    weight = torch.randn(8, 16, requires_grad=True)
    with SimulatedBf16():
        y = torch.nn.functional.linear(x, weight)
        z = torch.relu(y) + 1e-3 * x[:, :8]
        assert x.shape == (64, 16)  # property reads still work inside
    assert is_bf16_exact(y) and is_bf16_exact(z)
    # The product used rounded operands: it equals fp32 linear of the rounded inputs, rounded.
    expected = round_to_bf16(torch.nn.functional.linear(round_to_bf16(x), round_to_bf16(weight)))
    assert torch.equal(y, expected)
    z.sum().backward()
    assert is_bf16_exact(weight.grad)  # the gradient came back through bf16 roundings
    assert not is_bf16_exact(torch.nn.functional.linear(x, weight))  # outside, plain fp32


def test_is_much_closer_to_real_bf16_autocast_than_fp32_is(
    net_and_batch: tuple[BCNetwork, dict[str, Tensor]],
) -> None:
    net, batch = net_and_batch
    net.eval()  # batch statistics would amplify single-ulp differences into the comparison
    real_out, real_grad = forward_backward(net, batch, lambda: torch.autocast("cpu", dtype=torch.bfloat16))
    sim_out, sim_grad = forward_backward(net, batch, SimulatedBf16)
    fp32_out, fp32_grad = forward_backward(net, batch, contextlib.nullcontext)
    # Measured on an AMD EPYC (AVX2), torch 2.13: 0.0024 vs 0.0071 at the output, 0.008 vs 0.072 in the
    # gradient; a regression test: the factors 0.5 and 0.25 keep a margin over these measurements, they are
    # not a bound the simulation guarantees on other CPUs or torch versions.
    assert relative(sim_out, real_out) < 0.5 * relative(fp32_out, real_out)
    assert relative(sim_grad, real_grad) < 0.25 * relative(fp32_grad, real_grad)


def test_trains_a_tiny_run_and_records_the_choice(tmp_path: Path, pick_data: Path) -> None:
    summary = train_bc(
        tiny(bf16_simulated=True, channels_last=True), pick_data, tmp_path / "r", progress=False
    )
    assert summary["finished"] and summary["bf16_simulated"] and not summary["bf16"]
    assert read_yaml(tmp_path / "r" / "config.yaml")["config"]["bf16_simulated"] is True
    fp32 = train_bc(tiny(), pick_data, tmp_path / "fp32", progress=False)
    assert summary["final_train_loss"] != fp32["final_train_loss"]  # the roundings changed the trajectory
    with pytest.raises(ConfigError, match="exclude each other; pass `--no-bf16` with `--bf16-simulated`"):
        tiny(bf16=True, bf16_simulated=True)


def test_runs_written_before_the_switch_existed_still_resume(tmp_path: Path, pick_data: Path) -> None:
    run = tmp_path / "old"
    train_bc(tiny(), pick_data, run, progress=False, max_epochs_this_call=1)
    config = (run / "config.yaml").read_text()
    assert "bf16_simulated: false" in config
    (run / "config.yaml").write_text(config.replace("  bf16_simulated: false\n", ""))  # an older version's
    resumed = train_bc(tiny(), pick_data, run, progress=False)
    assert resumed["finished"] and resumed["resumed"]
    with pytest.raises(ConfigError, match=r"bf16_simulated: .* -> True"):
        train_bc(tiny(bf16_simulated=True), pick_data, tmp_path / "old", progress=False)
