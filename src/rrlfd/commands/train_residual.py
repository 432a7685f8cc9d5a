"""``rrlfd train-residual``: train a residual policy with DMPO on top of a frozen BC run (or resume it)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import tyro

from rrlfd.rl.dmpo.config import DMPO_PRESETS, DMPOConfig
from rrlfd.rl.residual.config import RESIDUAL_PRESETS, ResidualConfig
from rrlfd.utils import print_json_line

PresetName = Literal["paper", "cpu", "fast", "tiny"]
DEFAULT_PRESET: PresetName = "cpu"
_DEFAULT = RESIDUAL_PRESETS[DEFAULT_PRESET]


@dataclass(frozen=True)
class Args:
    """Train a residual policy with DMPO on a frozen BC run's features, base action and proprioception.

    Evaluates at frame 0 and every `--eval-every` frames on the held-out states (base + mean residual), logs
    curves to OUT/metrics.csv and TensorBoard, checkpoints, and resumes from OUT after an interruption. The
    preset gives the defaults (`paper`: the original's run.sh, `cpu`: about an hour here, `fast`: a cheaper
    critic stepped twice as often, for short budgets, `tiny`: tests).
    """

    bc: Path
    """The BC run directory (`rrlfd train-bc --out ...`)."""
    out: Path
    """The residual run directory; an existing one must hold this same run (it is resumed)."""
    preset: PresetName = DEFAULT_PRESET
    """Defaults for every other flag: `paper`, `cpu`, `fast` (short CPU budgets) or `tiny`."""
    task: str | None = None
    """Checked against the BC run's task if given."""
    frames: int = _DEFAULT.residual.frames
    """Env steps to train for."""
    c: float = _DEFAULT.residual.residual_scale
    """Residual scale: env action = base + [r_grip, c·σ·r] (σ: the demos' action std; the paper: 1)."""
    init_std: float = _DEFAULT.dmpo.policy_init_std
    """Initial std of the residual policy, in normalized residual units (run.sh: 0.1)."""
    lr: float = _DEFAULT.dmpo.policy_lr
    """Adam learning rate of the policy and the critic (run.sh: 3.3e-4)."""
    batch_size: int = _DEFAULT.dmpo.batch_size
    """Learner batch size (one learner step per batch_size / samples_per_insert env steps)."""
    samples_per_insert: float = _DEFAULT.dmpo.samples_per_insert
    """Replayed samples per inserted transition (Acme: 32)."""
    num_samples: int = _DEFAULT.dmpo.num_samples
    """N: actions sampled from the target policy per state (Acme: 20)."""
    mpo_constants: Literal["paper", "acme"] | None = None
    """MPO dual constants: `paper` = Acme before May 2022 (what RRLfD ran), `acme` = Acme's current ones
    (default: the preset's)."""
    epsilon_mean: float | None = None
    """KL bound on the policy mean's change per target period, per dimension (default: the preset's)."""
    init_log_temperature: float | None = None
    """Initial E-step temperature before softplus (default: the preset's)."""
    critic_warmup_steps: int = _DEFAULT.dmpo.critic_warmup_steps
    """Learner steps that fit only the critic before the policy moves (0: off, as in the paper)."""
    n_step: int = _DEFAULT.dmpo.n_step
    """Length of the n-step returns in replay (Acme and the paper: 5)."""
    discount: float = _DEFAULT.dmpo.discount
    """γ, the per-step discount (the paper: 0.99)."""
    visible_state: Literal["robot", "full"] = _DEFAULT.residual.visible_state  # type: ignore[assignment]
    """What state the residual sees beside the base action (and BC features): `robot` (the paper) or `full`
    (also the object positions, UR5 only; privileged, the original's `residual_visible_state`)."""
    base_features: bool = _DEFAULT.residual.base_features
    """The residual sees the BC features (the paper); `--no-base-features`: the base action and the visible
    state only (with `--visible-state full`, the original's full-state residual)."""
    bootstrap_time_limit: bool = _DEFAULT.residual.bootstrap_time_limit
    """Bootstrap at the time limit of a training episode (the paper); off: the time limit ends the task."""
    eval_every: int = _DEFAULT.residual.eval_every
    """Evaluate every this many frames (and at frame 0 and at the end)."""
    eval_episodes: int = _DEFAULT.residual.eval_episodes
    """Episodes per evaluation (held-out seeds from 5000)."""
    eval_workers: int = 0
    """Worker processes per evaluation (0: one per core)."""
    checkpoint_every: int = _DEFAULT.residual.checkpoint_every
    """Save the resumable state every this many frames."""
    seed: int = _DEFAULT.residual.seed
    """Seed of the networks, the samplers and the replay."""
    device: str = "cpu"
    """Where the learner runs (`cpu` or `cuda`)."""
    progress: bool = True
    """Show a progress bar on stderr."""

    def configs(self) -> tuple[ResidualConfig, DMPOConfig]:
        """The preset's configs with this command's overrides."""
        preset = RESIDUAL_PRESETS[self.preset]
        overrides: dict[str, Any] = {}
        if self.mpo_constants is not None:
            constants = DMPO_PRESETS[self.mpo_constants]
            for name in ("epsilon_mean", "init_log_temperature", "init_log_alpha_mean", "init_log_alpha_std"):
                overrides[name] = getattr(constants, name)
        # Explicit bounds win over the named constants.
        for name in ("epsilon_mean", "init_log_temperature"):
            if getattr(self, name) is not None:
                overrides[name] = getattr(self, name)
        dmpo = dataclasses.replace(
            preset.dmpo,
            **overrides,
            policy_init_std=self.init_std,
            policy_lr=self.lr,
            critic_lr=self.lr,
            batch_size=self.batch_size,
            samples_per_insert=self.samples_per_insert,
            num_samples=self.num_samples,
            critic_warmup_steps=self.critic_warmup_steps,
            n_step=self.n_step,
            discount=self.discount,
        )
        residual = dataclasses.replace(
            preset.residual,
            frames=self.frames,
            residual_scale=self.c,
            visible_state=self.visible_state,
            base_features=self.base_features,
            bootstrap_time_limit=self.bootstrap_time_limit,
            eval_every=self.eval_every,
            eval_episodes=self.eval_episodes,
            eval_workers=self.eval_workers,
            checkpoint_every=self.checkpoint_every,
            seed=self.seed,
            device=self.device,
        )
        return residual, dmpo


def _preset_args(name: PresetName) -> Args:
    preset = RESIDUAL_PRESETS[name]
    r, d = preset.residual, preset.dmpo
    return Args(
        bc=tyro.MISSING,  # type: ignore[arg-type]  # required flags
        out=tyro.MISSING,  # type: ignore[arg-type]
        preset=name,
        frames=r.frames,
        c=r.residual_scale,
        init_std=d.policy_init_std,
        lr=d.policy_lr,
        batch_size=d.batch_size,
        samples_per_insert=d.samples_per_insert,
        num_samples=d.num_samples,
        critic_warmup_steps=d.critic_warmup_steps,
        n_step=d.n_step,
        discount=d.discount,
        visible_state=r.visible_state,  # type: ignore[arg-type]  # checked by ResidualConfig
        base_features=r.base_features,
        bootstrap_time_limit=r.bootstrap_time_limit,
        eval_every=r.eval_every,
        eval_episodes=r.eval_episodes,
        checkpoint_every=r.checkpoint_every,
        seed=r.seed,
    )


PRESETS: dict[str, Args] = {name: _preset_args(name) for name in RESIDUAL_PRESETS}  # type: ignore[arg-type]
"""The defaults of each `--preset` (``rrlfd.cli`` applies them before the explicit flags)."""


def run(args: Args) -> dict[str, Any]:
    """Train (or resume) and print the summary line."""
    from rrlfd.rl.residual.trainer import train_residual

    residual, dmpo = args.configs()
    summary = train_residual(args.bc, args.out, residual, dmpo, task=args.task, progress=args.progress)
    print_json_line(summary, args.out / "summary.json")
    return summary
