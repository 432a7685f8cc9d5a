"""DMPO hyper-parameters: one frozen dataclass and the two sets of MPO constants as presets.

The defaults are Acme's TF DMPO defaults as RRLfD ran them (Acme before 2022-05-24; docs/original.md §5.5,
§6.1, §6.2), with the RRLfD network and critic settings (run.sh: policy 3×256, critic 3×512, σ₀ = 0.1, atoms
on [0, 1]). RRLfD's run.sh used learning rates of 3.3e-4; Acme's default, kept here, is 1e-4.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Literal

from rrlfd.errors import require
from rrlfd.rl.schedule import ReplaySettings

_POSITIVE_FIELDS = (
    "policy_init_std",
    "epsilon",
    "epsilon_penalty",
    "epsilon_mean",
    "epsilon_std",
    "policy_lr",
    "critic_lr",
    "dual_lr",
    "samples_per_insert",
)
_COUNT_FIELDS = ("num_samples", "target_update_period")


@dataclass(frozen=True)
class DMPOConfig(ReplaySettings):
    """Distributional MPO (Abdolmaleki et al. 2018; Acme's ``DistributionalMPO``) settings.

    Every field is documented below; the documentation doubles as the ``--help`` text.
    """

    # Networks.
    policy_hidden_sizes: tuple[int, ...] = (256, 256, 256)
    """Layer sizes of the policy's torso (none: the Gaussian head alone, the fine-tuning baseline's)."""
    policy_torso: Literal["layernorm", "tanh"] = "layernorm"
    """``layernorm``: Acme's LayerNormMLP; ``tanh``: Linear → tanh layers, the shape of the hand_vil BC head's
    hidden layer (fine-tuning a BC policy with that head)."""
    critic_hidden_sizes: tuple[int, ...] = (512, 512, 512)
    """Layer sizes of the critic's LayerNormMLP torso."""
    policy_init_std: float = 0.1
    """Initial standard deviation of the Gaussian policy, per action dimension (RRLfD run.sh: 0.1)."""
    policy_min_std: float = 1e-10
    """Floor added to the policy's standard deviation (RRLfD passes 1e-10; Acme's head default is 1e-6)."""
    num_atoms: int = 51
    """K: atoms of the categorical critic."""
    vmin: float = 0.0
    """Value of the lowest critic atom (RRLfD run.sh: 0; its flag default was -2)."""
    vmax: float = 1.0
    """Value of the highest critic atom (RRLfD run.sh: 1; its flag default was 2)."""

    # Policy evaluation and improvement (E-step).
    num_samples: int = 20
    """N: actions drawn from the target policy at each next state (critic bootstrap and E-step)."""
    epsilon: float = 0.1
    """KL bound between the non-parametric (re-weighted) policy and the target policy."""
    init_log_temperature: float = 1.0
    """Initial temperature (and penalty temperature) before softplus; Acme changed 1 to 10 in 2022."""
    action_penalization: bool = True
    """MO-MPO action penalization: an extra objective -|a - clip(a, -1, 1)| with its own temperature."""
    epsilon_penalty: float = 1e-3
    """KL bound of the action-penalization objective."""

    # Policy fitting (M-step).
    epsilon_mean: float = 1e-3
    """KL bound on the change of the policy mean (per dimension); Acme changed 1e-3 to 2.5e-3 in 2022."""
    epsilon_std: float = 1e-6
    """KL bound on the change of the policy standard deviation (per dimension)."""
    init_log_alpha_mean: float = 1.0
    """Initial Lagrange multiplier of the mean constraint before softplus; Acme changed 1 to 10 in 2022."""
    init_log_alpha_std: float = 10.0
    """Initial Lagrange multiplier of the std constraint before softplus; Acme changed 10 to 1000 in 2022."""
    per_dim_constraining: bool = True
    """Constrain the KL of each action dimension separately (one multiplier per dimension)."""

    # Optimization.
    policy_lr: float = 1e-4
    """Adam learning rate of the policy (RRLfD run.sh: 3.3e-4)."""
    critic_lr: float = 1e-4
    """Adam learning rate of the critic (RRLfD run.sh: 3.3e-4)."""
    dual_lr: float = 1e-2
    """Adam learning rate of the temperatures and Lagrange multipliers."""
    max_grad_norm: float | None = 40.0
    """Clip the policy and the critic gradients (separately, not the duals) to this global norm; None: off."""
    target_update_period: int = 100
    """Copy the online policy and critic into their targets every this many learner steps (from step 0)."""
    critic_warmup_steps: int = 0
    """Learner steps that fit only the critic, the policy and the duals held (the burn-in of Silver et al.
    2018's residual policy learning); 0: off, as in Acme and RRLfD."""
    use_bf16: bool = False
    """Run the network passes of an update under bfloat16 autocast (losses and duals stay float32).
    Only for a GPU or a CPU with AVX512-BF16/AMX: other CPUs emulate bf16, several times slower."""
    compile: bool = False
    """Compile the update's target pass and losses with torch.compile: the same maths up to float rounding.
    Faster updates after a one-off warm-up of tens of seconds (inductor; on a CPU it needs a C++ compiler)."""

    # Update schedule (the replay fields: ``ReplaySettings``).
    samples_per_insert: float = 32.0
    """Samples replayed per transition inserted: a learner step per batch_size / samples_per_insert steps."""

    def __post_init__(self) -> None:
        """Check every field; raises ``ConfigError`` naming the field and the value received."""
        require(
            all(s >= 1 for s in self.policy_hidden_sizes),
            f"`policy_hidden_sizes` must be positive layer sizes (none: a linear head), got "
            f"{list(self.policy_hidden_sizes)}.",
        )
        require(
            self.policy_torso in ("layernorm", "tanh"),
            f"`policy_torso` must be layernorm or tanh, got {self.policy_torso!r}.",
        )
        sizes = self.critic_hidden_sizes
        require(
            len(sizes) > 0 and all(s >= 1 for s in sizes),
            f"`critic_hidden_sizes` must be a non-empty list of positive layer sizes, got {list(sizes)}.",
        )
        self._require_each(_POSITIVE_FIELDS, lambda value: value > 0, "> 0")
        self._require_each(("policy_min_std", "critic_warmup_steps"), lambda value: value >= 0, ">= 0")
        self._require_each(("num_atoms",), lambda value: value >= 2, "at least 2")
        self._require_each(_COUNT_FIELDS, lambda value: value >= 1, "at least 1")
        require(
            self.vmin < self.vmax, f"`vmin` must be below `vmax`, got vmin={self.vmin} and vmax={self.vmax}."
        )
        require(
            self.max_grad_norm is None or self.max_grad_norm > 0,
            f"`max_grad_norm` must be > 0 or None (no clipping), got {self.max_grad_norm}.",
        )
        self.check_replay()

    def _require_each(self, names: tuple[str, ...], ok: Callable[[Any], bool], requirement: str) -> None:
        for name in names:
            value = getattr(self, name)
            require(ok(value), f"`{name}` must be {requirement}, got {value}.")

    @property
    def observations_per_step(self) -> float:
        """Env steps per learner step: batch_size / samples_per_insert (8 at Acme's defaults)."""
        return self.batch_size / self.samples_per_insert


DMPO_PRESETS: dict[str, DMPOConfig] = {
    # Acme's MPO loss defaults before 2022-05-24 (commit ba77250), which RRLfD (2021) ran with.
    "paper": DMPOConfig(),
    # Acme's current defaults ("match Acme paper experiments").
    "acme": replace(
        DMPOConfig(),
        epsilon_mean=2.5e-3,
        init_log_temperature=10.0,
        init_log_alpha_mean=10.0,
        init_log_alpha_std=1000.0,
    ),
}
"""The two sets of MPO constants; every other field is the same in both."""
