"""TD3 settings, with the options of the newer off-policy residual methods each behind one field.

The defaults are TD3 (Fujimoto et al. 2018): two critics and the min of both, target-policy smoothing
(noise 0.2 clipped at 0.5), a policy update every second critic update, Polyak targets (τ = 0.005), Adam at
3e-4. The options: an ensemble of critics with the min over a random subset of them and LayerNorm after each
hidden layer (RLPD, Ball et al. 2023), several updates per env step (RLPD; ResFiT, Ankile et al. 2025, takes
4), a bounded policy (tanh times ``action_bound``: Policy Decorator, Yuan et al. 2024, bounds the residual).
The replay fields are every learner's (``ReplaySettings``).
"""

from __future__ import annotations

from dataclasses import dataclass

from rrlfd.errors import require
from rrlfd.rl.schedule import ReplaySettings


@dataclass(frozen=True)
class TD3Config(ReplaySettings):
    """Twin-delayed deterministic policy gradient settings (the ``--td3.`` flags).

    Every field is documented below; the documentation doubles as the ``--help`` text.
    """

    # Networks.
    policy_hidden_sizes: tuple[int, ...] = (256, 256)
    """Layer sizes of the policy's ReLU MLP."""
    critic_hidden_sizes: tuple[int, ...] = (256, 256)
    """Layer sizes of each critic's ReLU MLP."""
    critic_layer_norm: bool = True
    """LayerNorm after each hidden layer of the critics (RLPD); False: plain TD3 critics."""
    num_critics: int = 2
    """E: critics in the ensemble (TD3: 2; RLPD: 10)."""
    critic_min_over: int = 2
    """The target is the min over this many critics drawn at random each update (TD3: 2 of 2; RLPD: 2 of
    10); the policy ascends the mean of all E."""
    action_bound: float = 1.0
    """The policy outputs action_bound·tanh(·), in the agent's units (for a residual: demo action σ units,
    raw gripper); the critics clip actions to ±action_bound."""

    # Exploration and target smoothing, as fractions of ``action_bound``.
    exploration_std: float = 0.1
    """σ of the Gaussian noise added to the policy's action when acting (clipped to ±action_bound)."""
    target_noise: float = 0.2
    """σ of the target-policy smoothing noise (0: off, DDPG's target)."""
    target_noise_clip: float = 0.5
    """The smoothing noise is clipped to ±this."""
    vmin: float | None = None
    """Clip the TD target to at least this (None: unbounded). DMPO's categorical critic holds values in
    [vmin, vmax] by its support; the sparse success reward's returns lie in [0, 1] (HER clips so)."""
    vmax: float | None = None
    """Clip the TD target to at most this (None: unbounded)."""

    # Optimization.
    policy_lr: float = 3e-4
    """Adam learning rate of the policy."""
    critic_lr: float = 3e-4
    """Adam learning rate of the critics."""
    max_grad_norm: float | None = None
    """Clip the policy and the critic gradients (separately) to this global norm; None: off (TD3)."""
    bc_alpha: float | None = None
    """TD3+BC's α (Fujimoto & Gu 2021) with the base as the behaviour: the policy loss is
    −α·Q/mean|Q| + residual², which keeps the residual near 0 (the base) wherever the critic's gradient is
    weak; None: plain TD3 (on sparse rewards its policy can follow the untrained critic to the bound)."""
    bc_q_floor: float = 0.0
    """With ``bc_alpha``: the normaliser mean|Q| is taken as at least this (0: TD3+BC's own). On sparse 0/1
    rewards Q starts near 0, where α/mean|Q| lets the untrained critic's gradient outweigh the base's pull."""
    policy_delay: int = 2
    """Update the policy and the targets every this many critic updates (TD3: 2)."""
    tau: float = 0.005
    """Polyak step of the targets: θ′ ← (1 − τ)θ′ + τθ at each policy update."""
    use_bf16: bool = False
    """Run the network passes of an update under bfloat16 autocast (losses and targets stay float32).
    Only for a GPU or a CPU with AVX512-BF16/AMX: other CPUs emulate bf16, several times slower."""

    # Update schedule (the replay fields: ``ReplaySettings``).
    updates_per_step: float = 1.0
    """Learner steps per env step, the update-to-data ratio (below 1: one step every int(1/x) env steps)."""

    def __post_init__(self) -> None:
        """Check every field; raises ``ConfigError`` naming the field and the value received."""
        for name in ("policy_hidden_sizes", "critic_hidden_sizes"):
            sizes = getattr(self, name)
            require(
                len(sizes) > 0 and all(s >= 1 for s in sizes),
                f"`{name}` must be a non-empty list of positive layer sizes, got {list(sizes)}.",
            )
        for name in ("action_bound", "policy_lr", "critic_lr", "tau", "updates_per_step"):
            require(getattr(self, name) > 0, f"`{name}` must be > 0, got {getattr(self, name)}.")
        for name in ("exploration_std", "target_noise", "target_noise_clip", "bc_q_floor"):
            require(getattr(self, name) >= 0, f"`{name}` must be >= 0, got {getattr(self, name)}.")
        for name in ("num_critics", "critic_min_over", "policy_delay"):
            require(getattr(self, name) >= 1, f"`{name}` must be at least 1, got {getattr(self, name)}.")
        require(
            self.critic_min_over <= self.num_critics,
            f"`critic_min_over` ({self.critic_min_over}) must be at most `num_critics` ({self.num_critics}).",
        )
        require(
            self.vmin is None or self.vmax is None or self.vmin < self.vmax,
            f"`vmin` must be below `vmax`, got vmin={self.vmin} and vmax={self.vmax}.",
        )
        require(self.tau <= 1, f"`tau` must be in (0, 1], got {self.tau}.")
        bc_alpha = self.bc_alpha
        require(bc_alpha is None or bc_alpha > 0, f"`bc_alpha` must be > 0 or None, got {bc_alpha}.")
        require(
            self.max_grad_norm is None or self.max_grad_norm > 0,
            f"`max_grad_norm` must be > 0 or None (no clipping), got {self.max_grad_norm}.",
        )
        require(
            self.updates_per_step <= 1 or float(self.updates_per_step).is_integer(),
            f"`updates_per_step` above 1 must be a whole number, got {self.updates_per_step}.",
        )
        self.check_replay()

    @property
    def observations_per_step(self) -> float:
        """Env steps per learner step: 1 / updates_per_step."""
        return 1.0 / self.updates_per_step


TD3_PRESETS: dict[str, TD3Config] = {
    # TD3 as published, with the n-step replay the residual methods use.
    "td3": TD3Config(critic_layer_norm=False),
    # Short budgets on a CPU: LayerNorm twin critics, an update every second env step (about DMPO fast's
    # cost per frame on 2 cores), the residual methods' γ = 0.995, and a strong pull toward the base:
    # without it, or at TD3+BC's α = 2.5, Pick's training episodes stopped succeeding
    # (benchmarks/residual_learners.md).
    "fast": TD3Config(updates_per_step=0.5, discount=0.995, bc_alpha=0.1),
    # Tests: small networks and batches.
    "tiny": TD3Config(
        policy_hidden_sizes=(32, 32), critic_hidden_sizes=(32, 32), batch_size=16, min_replay_size=50
    ),
}
"""Named TD3 settings; the residual presets pick theirs by name (``rrlfd.rl.residual.config``)."""
