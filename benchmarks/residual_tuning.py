"""Which DMPO settings let the residual beat its base within a short CPU budget (UR5 Pick, 64 px).

Trains one residual run per variant on the same frozen BC run, evaluating on the 100 held-out states
(seeds 5000-5099) every `--eval-every` frames, and compares each evaluation with the BC run's own evaluation
state by state (gained / lost states, exact sign test). The results we measured are in `residual_tuning.md`.

    rrlfd quickstart --out runs/qs                 # or any `rrlfd train-bc` run evaluated with `rrlfd eval`
    python benchmarks/residual_tuning.py --bc runs/qs/bc --variants fast paper --frames 40000

The variants start from the `cpu` residual preset (the paper's run.sh learner) and change only what their
name says. Run two side by side with `OMP_NUM_THREADS=1` on a 2-core machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from rrlfd.eval.protocol import (
    DEFAULT_EVAL_EPISODES,
    DEFAULT_EVAL_SEED,
    default_eval_dir,
    read_per_seed_success,
)
from rrlfd.eval.stats import paired_sign_test
from rrlfd.experiments.pipeline import train_residual
from rrlfd.rl.residual import EVAL_HISTORY_FILE
from rrlfd.rl.residual.config import RESIDUAL_PRESETS

# `fast` as these rows measured it (until 2026-12-16): a 3x256 critic, a learner step per 4 frames, γ = 0.99.
# The `fast` preset now also has γ = 0.999: the `fast_discount_0.999` row.
_FAST = {"critic_hidden_sizes": (256, 256, 256), "samples_per_insert": 64.0}

VARIANTS: dict[str, dict] = {
    "paper": {},
    "eps_mean_1e-2": {"epsilon_mean": 1e-2},
    "eps_mean_1e-2_cold": {"epsilon_mean": 1e-2, "init_log_temperature": -3.0},
    "critic_256": {"critic_hidden_sizes": (256, 256, 256)},
    "fast": _FAST,
    "fast_step_per_2": {**_FAST, "samples_per_insert": 128.0},
    "fast_init_std_0.05": {**_FAST, "policy_init_std": 0.05},
    "fast_critic_warmup": {**_FAST, "critic_warmup_steps": 1500},
    "fast_n_step_20": {**_FAST, "n_step": 20},
    "fast_discount_0.999": {**_FAST, "discount": 0.999},
    "fast_discount_0.999_n_step_20": {**_FAST, "discount": 0.999, "n_step": 20},
    "fast_discount_0.999_time_limit_ends": {**_FAST, "discount": 0.999},
    "fast_discount_0.999_critic_warmup": {**_FAST, "discount": 0.999, "critic_warmup_steps": 1500},
    "fast_discount_0.999_object_positions": {**_FAST, "discount": 0.999},
    "fast_discount_0.999_object_positions_eps_mean_1e-2": {**_FAST, "discount": 0.999, "epsilon_mean": 1e-2},
    "fast_discount_0.999_object_positions_eps_mean_3e-3": {**_FAST, "discount": 0.999, "epsilon_mean": 3e-3},
    "fast_discount_0.999_full_state_residual": {**_FAST, "discount": 0.999},
}
"""DMPO overrides of each variant on the `cpu` preset (the paper's learner). `fast`: a 3x256 critic
and a learner step per 4 frames (the `fast` preset until 2026-12-16); the `fast_*` variants change one
thing of it: a learner step per 2 frames, half the initial policy std, 1500 learner steps (7k frames)
that fit only the critic before the policy moves, 20-step returns instead of 5, or γ = 0.999 instead of
0.99 (the `fast` preset since 2026-12-17), or both of the last two; `fast_discount_0.999_time_limit_ends`
is γ = 0.999 and also ends the task at the time limit instead of bootstrapping there (its
RESIDUAL_OVERRIDES entry); `fast_discount_0.999_critic_warmup` is γ = 0.999 with the 1500-step critic
burn-in; `fast_discount_0.999_object_positions` is γ = 0.999 with the object positions among the
residual's inputs (`visible_state="full"`), and with ε_mean 1e-2 or 3e-3 besides;
`fast_discount_0.999_full_state_residual` also drops the BC features (`base_features=False`: the
original's full-state residual, on the base action, the robot state and the object positions)."""

RESIDUAL_OVERRIDES: dict[str, dict] = {
    "fast_discount_0.999_time_limit_ends": {"bootstrap_time_limit": False},
    "fast_discount_0.999_object_positions": {"visible_state": "full"},
    "fast_discount_0.999_object_positions_eps_mean_1e-2": {"visible_state": "full"},
    "fast_discount_0.999_object_positions_eps_mean_3e-3": {"visible_state": "full"},
    "fast_discount_0.999_full_state_residual": {"visible_state": "full", "base_features": False},
}
"""ResidualConfig overrides of the variants that change more than the learner."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bc", type=Path, required=True, help="a BC run evaluated on the held-out states")
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--frames", type=int, default=40_000)
    parser.add_argument("--eval-every", type=int, default=20_000)
    parser.add_argument("--eval-episodes", type=int, default=DEFAULT_EVAL_EPISODES)
    parser.add_argument("--eval-workers", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/bench_residual_tuning"))
    args = parser.parse_args()

    base_csv = default_eval_dir(args.bc, DEFAULT_EVAL_SEED, args.eval_episodes) / "episodes.csv"
    if not base_csv.is_file():
        raise SystemExit(
            f"error: {base_csv} is missing; run `rrlfd eval --policy {args.bc} --episodes "
            f"{args.eval_episodes}` first."
        )
    base = read_per_seed_success(base_csv)
    preset = RESIDUAL_PRESETS["cpu"]
    for name in args.variants:
        residual = dataclasses.replace(
            preset.residual,
            frames=args.frames,
            eval_every=args.eval_every,
            eval_at_start=False,  # the BC evaluation is the reference
            eval_episodes=args.eval_episodes,
            eval_workers=args.eval_workers,
            seed=args.seed,
            **RESIDUAL_OVERRIDES.get(name, {}),
        )
        dmpo = dataclasses.replace(preset.dmpo, **VARIANTS[name])
        run_dir = args.out / name
        train_residual(
            f"bc:{args.bc}", None, run_dir, preset="cpu", residual=residual, dmpo=dmpo, progress=False
        )
        history = json.loads((run_dir / EVAL_HISTORY_FILE).read_text())["evaluations"]
        for record in history:
            episodes = run_dir / record.get("eval_dir", f"eval/residual_{record['frames']:09d}")
            paired = paired_sign_test(base, read_per_seed_success(episodes))
            row = {"variant": name, "frames": record["frames"], "success_rate": record["success_rate"]}
            print(json.dumps({**row, "ci95": record["ci95"], **paired.as_dict()}), flush=True)


if __name__ == "__main__":
    main()
