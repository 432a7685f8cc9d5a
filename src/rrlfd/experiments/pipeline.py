"""Train a residual on any base: the base, the evaluation protocol and the trainer wired together.

This is the layer that knows both the library's pieces and how they meet: it turns a base (an object, a
``--base`` spec, a ``BaseSource``) into a factory, binds the shared evaluation protocol to the task, and hands
both to ``ResidualTrainer`` as values.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from rrlfd.base_policy import BasePolicy
from rrlfd.envs import get_task
from rrlfd.errors import ConfigError
from rrlfd.eval.protocol import EvalConfig, evaluate_to_dir
from rrlfd.policies import BaseSource, base_source, parse_base
from rrlfd.rl.dmpo.config import DMPOConfig
from rrlfd.rl.methods import get_method
from rrlfd.rl.residual import RESIDUAL_PRESETS, Evaluator, ResidualConfig, ResidualTrainer
from rrlfd.rl.scratch import NONE_BASE
from rrlfd.rl.td3.config import TD3Config


def make_evaluator(task: str, env_kwargs: Mapping[str, Any], cfg: ResidualConfig) -> Evaluator:
    """The evaluation protocol on ``cfg``'s held-out seeds, episodes and workers: the trainer's callable."""
    eval_cfg = EvalConfig(episodes=cfg.eval_episodes, seed=cfg.eval_seed, workers=cfg.eval_workers)
    return functools.partial(evaluate_to_dir, task, dict(env_kwargs), eval_cfg)


DEFAULT_SCRATCH_IMAGE_SIZE = {"ur5": 64, "adroit": 84}
"""The camera of RL from images without a BC run to copy it from (the quickstart's BC sizes)."""


def rl_base_source(method: str, task: str | None, bc: str | None, image_size: int | None) -> BaseSource:
    """The base method ``method`` starts from: the BC run ``bc``, or no base (with the camera it needs).

    RL from images without a base takes the BC run's camera settings when ``bc`` is given, so that it sees
    the frames the BC policy saw.

    Raises:
        ConfigError: a BC method without ``bc``, a from-scratch method without ``task``, or an image size
            where none is used.
    """
    spec = get_method(method)
    bc_source = None if bc is None else parse_base(bc if bc.startswith("bc:") else f"bc:{bc}", task)
    if spec.base == "bc":
        if bc_source is None:
            raise ConfigError(f"`--method {method}` starts from a BC run; pass `--bc RUN_DIR`.")
        if image_size is not None:
            raise ConfigError("`--image-size` is for `scratch-image`; the BC run fixes the camera here.")
        return bc_source
    task = task if bc_source is None else bc_source.task
    if task is None:
        raise ConfigError(f"`--method {method}` needs `--task` (or a `--bc` run to take it from).")
    if not spec.camera:
        return parse_base(NONE_BASE, task)
    if bc_source is not None and image_size is not None:
        raise ConfigError("`--image-size` or `--bc`: the BC run fixes the camera of RL from images.")
    env_kwargs = {} if bc_source is None else dict(bc_source.env_kwargs)
    size = env_kwargs.get("image_size") or image_size or DEFAULT_SCRATCH_IMAGE_SIZE[get_task(task).suite]
    source = parse_base(f"{NONE_BASE}:{int(size)}", task)
    return dataclasses.replace(source, env_kwargs={**source.env_kwargs, **env_kwargs})


def train_residual(
    base: BasePolicy | str | BaseSource,
    task: str | None = None,
    out: Path | str = Path("runs/residual"),
    *,
    preset: str = "cpu",
    residual: ResidualConfig | None = None,
    dmpo: DMPOConfig | None = None,
    td3: TD3Config | None = None,
    progress: bool = True,
    **overrides: Any,
) -> dict[str, Any]:
    """Train (or resume) a residual policy on a frozen base and return the run's summary.

    Args:
        base: a ``BasePolicy`` object, a base spec (``bc:RUN_DIR``, ``scripted[:NOISE]``,
            ``python:module:factory``) or a ``BaseSource``.
        task: the task (required for a base that is not a BC run; checked against a BC run's task).
        out: the run directory (resumed if it holds the same run).
        preset: the preset of ``rrlfd.rl.residual.RESIDUAL_PRESETS`` whose settings are the defaults.
        residual: residual settings (default: the preset's, with ``overrides``).
        dmpo: DMPO settings (default: the preset's), when ``residual.learner`` is ``dmpo``.
        td3: TD3 settings (default: the preset's), when it is ``td3``.
        progress: show a progress bar.
        **overrides: ``ResidualConfig`` fields that replace the preset's (``frames=5000``, ``seed=1``).

    Returns:
        The summary: success at frame 0 and at the end, what the residual saw, the learner, frames, paths.
    """
    if preset not in RESIDUAL_PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of: {', '.join(RESIDUAL_PRESETS)}.")
    settings = RESIDUAL_PRESETS[preset]
    residual = dataclasses.replace(residual or settings.residual, **overrides)
    source = base if isinstance(base, BaseSource) else base_source(base, task)
    if residual.device != "cpu":  # the batched BC inference goes where the learner goes
        source = source.on_device(residual.device)
    trainer = ResidualTrainer(
        Path(out),
        source.factory,
        source.task,
        source.env_kwargs,
        residual,
        (td3 or settings.td3) if residual.learner == "td3" else (dmpo or settings.dmpo),
        make_evaluator(source.task, source.env_kwargs, residual),
        base_id=source.base_id,
        preset=preset,
    )
    return trainer.train(progress=progress)
