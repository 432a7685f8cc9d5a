"""BC training: Adam on the BC loss, validation every epoch, best/last checkpoints, resuming.

docs/original.md §4.6.

``train_bc`` runs one ``rrlfd train-bc`` call end to end in a run directory (``rrlfd.runs``):

1. checks the dataset (task, image size) and the run directory (new, the same unfinished run to resume, the
   same finished run to report, or something else: an error, never an overwrite);
2. writes ``config.yaml`` (the resolved config and what identifies the run), ``run.json`` (what ``rrlfd eval``
   needs) and ``split.json`` (the train/validation split; the residual stage recomputes the same statistics
   from it, ``rebuild_norm_stats``);
3. validates once before training (epoch 0, as the original), then trains epoch by epoch, validating after
   each, keeping ``checkpoints/best`` (lowest validation loss, the original's ``ckpt``; with ``select_by
   success``, the most successes in rollouts after each epoch) and ``checkpoints/last``, logging
   ``metrics.csv`` + TensorBoard, and saving ``train_state.pt`` (network, optimizer, sampler epochs, RNG
   states, best so far, counters) after every epoch;
4. writes ``summary.json`` when the last epoch is done.

A resumed run continues from its last finished epoch and ends with the same weights as an uninterrupted one:
sample order and augmentation come from ``SeededSampler`` (seed, epoch), the only other randomness (dropout of
the hand_vil encoder) from the saved torch RNG state.

Shapes: B batch, K target offsets, Dc continuous action dims, C/H/W image, P proprioception dims.
"""

from __future__ import annotations

import random
import shutil
import time
import warnings
from collections.abc import Iterator
from contextlib import AbstractContextManager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import DataLoader

from rrlfd import __version__
from rrlfd import keys as rk
from rrlfd.bc.bf16_simulation import SimulatedBf16
from rrlfd.bc.config import DEFAULT_INPUTS, BCConfig, bc_input_keys, cpu_has_native_bf16
from rrlfd.bc.loss import bc_loss
from rrlfd.bc.network import BCNetwork
from rrlfd.bc.policy import ActionSpec, ObservationSpec
from rrlfd.bc.selection import BEST, LAST, Checkpointer, Rollouts, make_rollouts, rank
from rrlfd.checkpoint import load_state, save_state
from rrlfd.data import (
    BCDataConfig,
    DatasetInfo,
    DataSplit,
    DemoArrays,
    NormStats,
    channels_per_frame,
    compute_bc_stats,
    crop_margin,
    make_bc_dataloaders,
    open_dataset,
)
from rrlfd.envs import TaskSpec, get_task, make_env
from rrlfd.errors import ConfigError, MissingFileError
from rrlfd.machine import machine_name
from rrlfd.metrics import MetricsLogger
from rrlfd.runs import RunDir, check_same_run, read_json, read_yaml, write_json, write_run_info, write_yaml
from rrlfd.utils import seed_everything

RUN_KIND = "bc"
_POSTFIX_EVERY = 10
"""Update the progress bar's loss every this many batches (the only `.item()` inside an epoch)."""
_TERMS = ("loss", "l2", "ce", "grip_accuracy")
_SELECTION = ("select_by", "select_episodes", "select_seed")
_IDENTITY_DEFAULTS = {
    "config": {"data": {"inputs": DEFAULT_INPUTS}, **{key: getattr(BCConfig(), key) for key in _SELECTION}}
}
"""Identity values of options added after runs were written: a run that lacks one did this
(``check_same_run``)."""


class BCTrainer:
    """Train a ``BCNetwork`` with the RRLfD BC objective (Alakuijala et al. 2021, docs/original.md §4.5–4.6).

    Owns the network, the Adam optimizer and the counters; ``state_dict``/``load_state_dict`` cover everything
    needed to resume bit for bit (with the loaders' sampler and generator states).

    Args:
        cfg: the training config.
        network: the network to train (moved to ``device``).
        train_loader: the training batches (``make_bc_dataloaders``).
        val_loader: the validation batches.
        device: where to train.
        progress: show a progress bar per epoch.
    """

    def __init__(
        self,
        cfg: BCConfig,
        network: BCNetwork,
        train_loader: DataLoader,
        val_loader: DataLoader,
        device: str | torch.device = "cpu",
        progress: bool = True,
    ) -> None:
        self.cfg = cfg
        self.device = torch.device(device)
        self._memory_format = torch.channels_last if cfg.channels_last else torch.contiguous_format
        self.network = network.to(self.device, memory_format=self._memory_format)
        self.optimizer = torch.optim.Adam(network.parameters(), lr=cfg.learning_rate, eps=cfg.adam_eps)
        self.train_loader, self.val_loader = train_loader, val_loader
        self.progress = progress
        self.epoch = 0
        self.samples = 0
        self.elapsed_s = 0.0
        self.best_epoch: int | None = None
        self.best_val_loss = float("inf")
        self.best_success: float | None = None
        self.last_metrics: dict[str, float | None] = {}
        self._warn_if_emulated_bf16()

    @property
    def batches_per_epoch(self) -> int:
        """Training batches per epoch (``max_batches_per_epoch`` caps the loader's length)."""
        count = len(self.train_loader)
        cap = self.cfg.max_batches_per_epoch
        return count if cap is None else min(count, cap)

    def _warn_if_emulated_bf16(self) -> None:
        if self.cfg.bf16 and self.device.type == "cpu" and not cpu_has_native_bf16():
            warnings.warn(
                "bf16 autocast on this CPU (no AMX or AVX512-BF16) is emulated and several times slower than "
                "fp32; pass `--no-bf16`.",
                stacklevel=3,
            )

    def _precision(self) -> AbstractContextManager:
        """Where the network's forward runs: bf16 autocast, its simulation, or plain fp32."""
        if self.cfg.bf16_simulated:
            return SimulatedBf16()
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.cfg.bf16)

    def _step_loss(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor, dict[str, Tensor]]:
        """Forward one batch; return the loss [], the batch size [] and the loss terms (0-d tensors)."""
        image = batch[rk.BATCH_IMAGE].to(self.device).contiguous(memory_format=self._memory_format)
        proprio = batch.get(rk.BATCH_PROPRIO)
        proprio = None if proprio is None else proprio.to(self.device)
        target = batch[rk.BATCH_ACTION].to(self.device)  # [B, K, Dc]
        label = batch.get(rk.BATCH_GRIP_LABEL)  # [B, K] or None
        label = None if label is None else label.to(self.device)
        with self._precision():
            output = self.network(image, proprio)
        loss, stats = bc_loss(output, target, label, self.cfg.l2_weight)  # fp32 even under autocast
        terms = {"loss": loss.detach(), "l2": stats.l2}
        if stats.ce is not None and stats.grip_accuracy is not None:
            terms |= {"ce": stats.ce, "grip_accuracy": stats.grip_accuracy}
        return loss, torch.tensor(float(image.shape[0])), terms

    @staticmethod
    def _means(sums: dict[str, Tensor], count: float, prefix: str) -> dict[str, float | None]:
        return {f"{prefix}/{term}": (float(sums[term]) / count if term in sums else None) for term in _TERMS}

    def _batches(self) -> Iterator[dict[str, Tensor]]:
        for index, batch in enumerate(self.train_loader):
            if index >= self.batches_per_epoch:
                break
            yield batch

    def train_epoch(self) -> dict[str, float | None]:
        """Run one epoch of Adam steps; return the sample-weighted mean terms and the throughput."""
        from tqdm import tqdm

        self.network.train()
        sums: dict[str, Tensor] = {}
        count = torch.tensor(0.0)
        start = time.perf_counter()
        bar = tqdm(
            total=self.batches_per_epoch,
            desc=f"epoch {self.epoch + 1}/{self.cfg.epochs}",
            unit="batch",
            leave=False,
            disable=not self.progress,
        )
        with bar:
            for index, batch in enumerate(self._batches()):
                loss, size, terms = self._step_loss(batch)
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                self.optimizer.step()
                for term, value in terms.items():
                    sums[term] = sums.get(term, torch.tensor(0.0)) + value.float().cpu() * size
                count += size
                bar.update(1)
                if (index + 1) % _POSTFIX_EVERY == 0 or index + 1 == self.batches_per_epoch:
                    bar.set_postfix(loss=f"{float(sums['loss'] / count):.4f}")
        seconds = time.perf_counter() - start
        num = float(count)
        self.epoch += 1
        self.samples += int(num)
        metrics = self._means(sums, num, "train")
        metrics["charts/samples_per_s"] = num / seconds if seconds > 0 else None
        return metrics

    def validate(self) -> dict[str, float | None]:
        """Return the sample-weighted mean loss terms over the validation split (eval mode, no gradients)."""
        self.network.eval()
        sums: dict[str, Tensor] = {}
        count = 0.0
        with torch.no_grad():
            for batch in self.val_loader:
                _, size, terms = self._step_loss(batch)
                for term, value in terms.items():
                    sums[term] = sums.get(term, torch.tensor(0.0)) + value.float().cpu() * size
                count += float(size)
        return self._means(sums, count, "val")

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume: network, optimizer, counters, best so far, sampler and RNG states."""
        return {
            "epoch": self.epoch,
            "samples": self.samples,
            "elapsed_s": self.elapsed_s,
            "best_epoch": self.best_epoch,
            "best_val_loss": self.best_val_loss,
            "best_success": self.best_success,
            "last_metrics": dict(self.last_metrics),
            "network": self.network.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "train_sampler_epoch": self.train_loader.sampler.epoch,
            "val_sampler_epoch": self.val_loader.sampler.epoch,
            "train_generator": self.train_loader.generator.get_state(),
            "val_generator": self.val_loader.generator.get_state(),
            "torch_rng": torch.get_rng_state(),
            "numpy_rng": np.random.get_state(),
            "python_rng": random.getstate(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore ``state_dict``'s output."""
        self.epoch, self.samples, self.elapsed_s = state["epoch"], state["samples"], state["elapsed_s"]
        self.best_epoch, self.best_val_loss = state["best_epoch"], state["best_val_loss"]
        self.best_success = state.get("best_success")  # states saved before `select_by` have none
        self.last_metrics = dict(state["last_metrics"])
        self.network.load_state_dict(state["network"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.train_loader.sampler.epoch = state["train_sampler_epoch"]
        self.val_loader.sampler.epoch = state["val_sampler_epoch"]
        self.train_loader.generator.set_state(state["train_generator"])
        self.val_loader.generator.set_state(state["val_generator"])
        torch.set_rng_state(state["torch_rng"])
        np.random.set_state(state["numpy_rng"])
        random.setstate(state["python_rng"])


def _dataset_info(data: Path, task: str | None) -> DatasetInfo:
    with open_dataset(data, task=task) as reader:
        return reader.info


def _resolve_image_size(cfg: BCConfig, info: DatasetInfo, spec: TaskSpec, data: Path) -> BCConfig:
    expected = cfg.expected_image_size(spec.suite)
    if expected is not None and expected != info.image_size:
        raise ConfigError(
            f"{data} was recorded at {info.image_size} px, but training asks for {expected} px frames; "
            f"collect a dataset at {expected} px (`rrlfd collect --task {spec.name} --image-size {expected} "
            f"--out FILE.h5`) or pass `--image-size {info.image_size}`."
        )
    return replace(cfg, image_size=info.image_size)


def _identity(cfg: BCConfig, info: DatasetInfo, data: Path) -> dict[str, Any]:
    """What makes a BC run itself: compared with an existing ``config.yaml`` before resuming."""
    return {
        "kind": RUN_KIND,
        "task": info.task,
        "data": {"path": str(data.resolve()), "created": info.created, "image_size": info.image_size},
        "config": cfg.to_dict(),
    }


def _input_dims(data_cfg: BCDataConfig, spec: TaskSpec, stats: NormStats) -> tuple[int, ...]:
    """The size of each non-image input key (``bc_input_keys``), from the statistics computed on them."""
    return tuple(len(stats.proprio[key].mean) for key in bc_input_keys(spec, data_cfg.inputs))


def _network_kwargs(
    cfg: BCConfig, spec: TaskSpec, stats: NormStats, margin: int, size: int
) -> dict[str, Any]:
    return {
        "encoder": cfg.encoder,
        "in_channels": cfg.data.num_frames * channels_per_frame(spec.image_key),
        "proprio_dim": sum(_input_dims(cfg.data, spec, stats)),
        "action_dim": spec.action_dim,
        "num_offsets": len(cfg.data.target_offsets),
        "gripper_index": spec.gripper_index,
        "num_frames": cfg.data.num_frames,
        "image_size": size - margin,
        "head": cfg.head,
    }


def _action_spec(spec: TaskSpec) -> ActionSpec:
    env = make_env(spec.name, image_size=None)  # state only: the action space does not depend on the camera
    try:
        return ActionSpec.from_space(env.action_space, spec.gripper_index)
    finally:
        env.close()


@dataclass(frozen=True)
class _OpenedRun:
    """What ``_open_run`` found: the dataset, the config resolved for it, and what the run directory holds."""

    cfg: BCConfig
    info: DatasetInfo
    spec: TaskSpec
    identity: dict[str, Any]
    existing: bool
    """The run directory holds this run (``config.yaml`` with the same identity)."""
    resuming: bool
    """... and its ``train_state.pt``: training continues from it."""
    finished_summary: dict[str, Any] | None
    """The stored ``summary.json`` if the run is already finished, else None."""


class _RunData(NamedTuple):
    """The loaders, the training statistics, the split and the env keyword arguments of a run."""

    train_loader: DataLoader
    val_loader: DataLoader
    stats: NormStats
    data_split: DataSplit
    env_kwargs: dict[str, Any]


def _summary(trainer: BCTrainer, run: RunDir, cfg: BCConfig, task: str, finished: bool) -> dict[str, Any]:
    last = trainer.last_metrics
    return {
        "task": task,
        "run_dir": str(run.path),
        "finished": finished,
        "epochs": trainer.epoch,
        "best_epoch": trainer.best_epoch,
        "best_val_loss": trainer.best_val_loss,
        "select_by": cfg.select_by,
        "best_success": trainer.best_success,
        "final_train_loss": last.get("train/loss"),
        "final_val_loss": last.get("val/loss"),
        "train_seconds": round(trainer.elapsed_s, 2),
        "samples": trainer.samples,
        "samples_per_s": round(trainer.samples / trainer.elapsed_s, 1) if trainer.elapsed_s > 0 else None,
        "image_size": cfg.image_size,
        "bf16": cfg.bf16,
        "machine": machine_name(),  # of the last call (a resumed run may have trained elsewhere before)
        "bf16_simulated": cfg.bf16_simulated,
        "checkpoint": str(run.checkpoint(BEST).with_suffix(".safetensors")),
    }


def train_bc(
    cfg: BCConfig,
    data: Path,
    out: Path,
    *,
    task: str | None = None,
    preset: str | None = None,
    workers: int = 0,
    resume: bool = True,
    device: str = "cpu",
    progress: bool = True,
    max_epochs_this_call: int | None = None,
) -> dict[str, Any]:
    """Train (or resume, or report) a BC run in ``out`` on the dataset ``data`` (see the module docstring).

    Args:
        cfg: the config (a preset with overrides).
        data: the HDF5 dataset.
        out: the run directory.
        task: if given, the task the dataset must hold (default: the dataset's).
        preset: the preset's name, recorded in ``config.yaml``.
        workers: DataLoader worker processes (0: load in the main process); results do not depend on it.
        resume: continue the same unfinished run in ``out``; ``False`` refuses to touch an unfinished run.
        device: where to train.
        progress: show progress bars.
        max_epochs_this_call: stop after this many epochs in this call (the run stays resumable).

    Returns:
        The summary (``best_epoch``, its ``best_val_loss`` and ``best_success``: its rollouts' success with
        ``select_by success``, else None; ``epochs``, ``train_seconds``, ``samples``, ``run_dir``, ...);
        ``finished`` says whether the run is complete, ``existing`` that it already was.

    Raises:
        MissingFileError: if ``data`` does not exist.
        DataError: if the dataset is damaged or of another task than ``task``.
        ConfigError: if the image size does not match, ``cfg.data.inputs`` is ``full`` on a dataset without
            the full-state keys, or ``out`` holds something other than this run.
    """
    data, run = Path(data), RunDir(Path(out))
    opened = _open_run(cfg, data, run, task, resume, max_epochs_this_call)
    if opened.finished_summary is not None:
        return {**opened.finished_summary, "existing": True}
    run_data = _write_run_files(opened, data, run, preset, workers)
    trainer, checkpointer = _build_or_resume(opened, run_data, data, run, device, progress)
    rollouts = make_rollouts(opened.cfg, run, opened.spec.name, run_data.env_kwargs)
    _train_epochs(trainer, checkpointer, run, rollouts, opened.resuming, max_epochs_this_call)
    return _finish(trainer, run, opened.spec.name, opened.resuming)


def _open_run(
    cfg: BCConfig,
    data: Path,
    run: RunDir,
    task: str | None,
    resume: bool,
    max_epochs_this_call: int | None,
) -> _OpenedRun:
    """Step 1: check the arguments, the dataset (task, image size) and what the run directory holds."""
    if max_epochs_this_call is not None and max_epochs_this_call < 1:
        raise ConfigError(f"`max_epochs_this_call` must be at least 1; got {max_epochs_this_call}.")
    if run.path.exists() and not run.path.is_dir():
        raise ConfigError(f"`--out` {run.path} is a file; pass a directory for the run.")
    info = _dataset_info(data, task)
    spec = get_task(info.task)
    cfg = _resolve_image_size(cfg, info, spec, data)
    identity = _identity(cfg, info, data)
    existing = check_same_run(run, identity, defaults=_IDENTITY_DEFAULTS)
    finished_summary = None
    if existing and run.summary.is_file():
        stored = read_json(run.summary)
        finished_summary = stored if stored.get("finished") else None
    resuming = existing and run.train_state.is_file()
    if finished_summary is None and resuming and not resume:
        raise ConfigError(
            f"{run.path} holds an unfinished run of this config; pass `--resume` to continue it or a new "
            "`--out`."
        )
    return _OpenedRun(cfg, info, spec, identity, existing, resuming, finished_summary)


def _write_run_files(
    opened: _OpenedRun, data: Path, run: RunDir, preset: str | None, workers: int
) -> _RunData:
    """Step 2: build the loaders (on the stored split when there is one); write config, split and run info."""
    cfg, spec = opened.cfg, opened.spec
    saved_split = None
    if opened.existing and run.split.is_file():
        saved_split = DataSplit.from_dict(read_json(run.split))
    train_loader, val_loader, stats, data_split = make_bc_dataloaders(
        data, spec.name, cfg.data, cfg.batch_size, workers, cfg.seed, data_split=saved_split
    )
    write_yaml(run.config, {**opened.identity, "preset": preset, "rrlfd_version": __version__})
    write_json(run.split, data_split.to_dict())
    env_kwargs = {**opened.info.env_config, "frame_stack": cfg.data.num_frames}
    write_run_info(run, RUN_KIND, spec.name, env_kwargs)
    return _RunData(train_loader, val_loader, stats, data_split, env_kwargs)


def _build_or_resume(
    opened: _OpenedRun, run_data: _RunData, data: Path, run: RunDir, device: str, progress: bool
) -> tuple[BCTrainer, Checkpointer]:
    """Step 3: seed, build the network and the trainer, then load the saved train state when resuming."""
    cfg, info, spec, stats = opened.cfg, opened.info, opened.spec, run_data.stats
    margin = crop_margin(info.image_size, cfg.data.crop_margin)
    seed_everything(cfg.seed)
    network_kwargs = _network_kwargs(cfg, spec, stats, margin, info.image_size)
    network = BCNetwork(**network_kwargs)
    trainer = BCTrainer(cfg, network, run_data.train_loader, run_data.val_loader, device, progress)
    observation = ObservationSpec(
        image_key=spec.image_key,
        image_size=info.image_size,
        crop_margin=margin,
        num_frames=cfg.data.num_frames,
        proprio_keys=bc_input_keys(spec, cfg.data.inputs),
        proprio_dims=_input_dims(cfg.data, spec, stats),
    )
    policy = {
        "task": spec.name,
        "network_kwargs": network_kwargs,
        "observation": observation,
        "action": _action_spec(spec),
        "stats": stats,
        "env": run_data.env_kwargs,
    }
    data_facts = {
        "path": str(data.resolve()),
        "created": info.created,
        "episodes": len(run_data.data_split.episode_lengths),
    }
    checkpointer = Checkpointer(run, cfg, data_facts, policy)
    if opened.resuming:
        trainer.load_state_dict(load_state(run.train_state))
    elif run.tensorboard.is_dir():  # an earlier attempt of this run stopped before its first saved state
        shutil.rmtree(run.tensorboard)
    return trainer, checkpointer


def _train_epochs(
    trainer: BCTrainer,
    checkpointer: Checkpointer,
    run: RunDir,
    rollouts: Rollouts | None,
    resuming: bool,
    max_epochs_this_call: int | None,
) -> None:
    """Step 4: validate the initial network (epoch 0, new runs only), then train and validate each epoch."""
    logger = MetricsLogger(run.metrics, run.tensorboard, "epoch", trainer.epoch if resuming else None)
    with logger:
        if not resuming:  # epoch 0: validation of the initial network, as the original
            start = time.perf_counter()
            metrics = trainer.validate()
            trainer.elapsed_s += time.perf_counter() - start
            _end_of_epoch(trainer, metrics, logger, checkpointer, run, rollouts)
        done_this_call = 0
        while trainer.epoch < trainer.cfg.epochs and (
            max_epochs_this_call is None or done_this_call < max_epochs_this_call
        ):
            start = time.perf_counter()
            metrics = trainer.train_epoch()
            metrics |= trainer.validate()
            trainer.elapsed_s += time.perf_counter() - start
            _end_of_epoch(trainer, metrics, logger, checkpointer, run, rollouts)
            done_this_call += 1


def _end_of_epoch(
    trainer: BCTrainer,
    metrics: dict[str, float | None],
    logger: MetricsLogger,
    checkpointer: Checkpointer,
    run: RunDir,
    rollouts: Rollouts | None,
) -> None:
    """Save ``last``, score it, log the epoch, save ``best`` if it ranks first so far, then the train state.

    The rank (``rrlfd.bc.selection.rank``): the rollouts' success after a training epoch with ``select_by
    success``, then the validation loss.
    """
    val_loss = metrics["val/loss"]
    checkpointer.save(trainer.network, trainer.epoch, LAST, val_loss)
    success = rollouts.success() if rollouts is not None and trainer.epoch > 0 else None
    metrics = {**metrics, **({"select/success": success} if rollouts is not None else {})}
    trainer.last_metrics = dict(metrics)
    logger.write(
        trainer.epoch,
        {**metrics, "charts/samples": float(trainer.samples), "charts/elapsed_s": trainer.elapsed_s},
    )
    improved = rank(val_loss, success) > rank(trainer.best_val_loss, trainer.best_success)
    if (val_loss is not None or success is not None) and improved:
        trainer.best_val_loss, trainer.best_success, trainer.best_epoch = val_loss, success, trainer.epoch
        checkpointer.save(trainer.network, trainer.epoch, BEST, val_loss)
    save_state(run.train_state, trainer.state_dict())


def _finish(trainer: BCTrainer, run: RunDir, task: str, resuming: bool) -> dict[str, Any]:
    """Step 5: the summary of this call, written to ``summary.json`` once the last epoch is done."""
    cfg = trainer.cfg
    finished = trainer.epoch >= cfg.epochs
    summary = {**_summary(trainer, run, cfg, task, finished), "resumed": resuming, "existing": False}
    if finished:
        write_json(run.summary, summary)
    return summary


def rebuild_norm_stats(run_dir: Path, data: Path | None = None) -> NormStats:
    """Recompute a BC run's normalization statistics from its dataset and stored split, bit for bit.

    Args:
        run_dir: the BC run directory (``config.yaml`` and ``split.json``).
        data: the dataset, if it moved (default: the path in ``config.yaml``).

    Returns:
        The statistics the run's checkpoints hold.

    Raises:
        MissingFileError: if the run's files or the dataset are missing.
        DataError: if the dataset no longer matches the stored split.
    """
    run = RunDir(Path(run_dir))
    for path in (run.config, run.split):
        if not path.is_file():
            raise MissingFileError(f"{path} does not exist; pass a `rrlfd train-bc` run directory.")
    stored = read_yaml(run.config)
    cfg = BCConfig.from_dict(stored["config"])
    spec = get_task(stored["task"])
    data_split = DataSplit.from_dict(read_json(run.split))
    with open_dataset(Path(data or stored["data"]["path"]), task=spec.name) as reader:
        arrays = DemoArrays.from_reader(reader, spec, cfg.data.max_episodes, cfg.data.inputs)
    return compute_bc_stats(arrays, spec, data_split, cfg.data.proprio_std_floor, cfg.data.inputs)
