"""Bases and policies from what a user names: run directories, `--base` specs, `--policy` arguments.

The one place that knows the kinds of run (``bc``, ``residual``) and builds what each needs: the library
layers below (``rrlfd.bc``, ``rrlfd.rl``, ``rrlfd.eval``) take bases and policy factories as values.

A base spec names the frozen policy a residual corrects:

- ``bc:RUN_DIR`` (or just ``RUN_DIR``): the BC policy of a ``rrlfd train-bc`` run;
- ``scripted`` or ``scripted:NOISE``: the UR5 task's scripted expert, with Gaussian noise of σ = NOISE
  (in units of the speed limit) on its linear velocity;
- ``python:package.module:factory``: ``factory(task)`` returns any ``rrlfd.base_policy.BasePolicy``; its
  ``env_kwargs`` attribute, if it has one, holds the ``make_env`` keyword arguments it needs;
- ``none`` or ``none:SIZE``: no base (RL from scratch), without a camera or with one of SIZE px.

Every factory returned here is picklable, so evaluation workers rebuild the same base.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rrlfd import runs
from rrlfd.base_policy import BasePolicy
from rrlfd.bc.policy import load_bc_policy
from rrlfd.envs import Policy, get_task
from rrlfd.errors import ConfigError, DataError, MissingFileError
from rrlfd.eval.protocol import PolicyFactory
from rrlfd.rl.residual import (
    ResidualConfig,
    ScriptedBase,
    describe_inputs,
    load_residual_policy,
    read_residual_metadata,
)
from rrlfd.rl.scratch import NONE_BASE, NullBase, null_env_kwargs

BC_PREFIX = "bc:"
SCRIPTED = "scripted"
PYTHON_PREFIX = "python:"
RUN_KINDS = ("bc", "residual")


@dataclass(frozen=True)
class BaseSource:
    """A base policy as a residual run records it.

    Args:
        base_id: the canonical spec (a BC run's absolute path, ``scripted[:NOISE]``, ``python:module:fn``).
        task: the task the base acts in.
        factory: builds the base (picklable).
        env_kwargs: ``make_env`` keyword arguments the base needs.
    """

    base_id: str
    task: str
    factory: Callable[[], BasePolicy]
    env_kwargs: dict[str, Any] = field(default_factory=dict)

    def on_device(self, device: str) -> BaseSource:
        """The same base run on ``device`` (a BC network; other bases have no device and stay as they are)."""
        factory = self.factory
        if isinstance(factory, functools.partial) and factory.func is load_bc_policy:
            keywords = {**factory.keywords, "device": device}
            factory = functools.partial(load_bc_policy, *factory.args, **keywords)
        return dataclasses.replace(self, factory=factory)


def read_run_info(run_dir: Path) -> dict[str, Any]:
    """Read ``run.json`` of a training run.

    Raises:
        MissingFileError: the directory or its ``run.json`` does not exist.
        DataError: ``run.json`` is not valid or names an unknown kind.
    """
    path = runs.RunDir(Path(run_dir)).run_info
    if not path.is_file():
        raise MissingFileError(
            f"no training run at {run_dir} (missing {path.name}); pass a directory written by "
            "`rrlfd train-bc` or `rrlfd train-residual`, or `--policy expert`."
        )
    info = runs.read_json(path)
    if info.get("kind") not in RUN_KINDS:
        raise DataError(f"{path}: unknown run kind {info.get('kind')!r}; expected one of {list(RUN_KINDS)}.")
    return info


def _user_base(module_name: str, function_name: str, task: str) -> BasePolicy:
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise ConfigError(f"cannot import {module_name!r} for `--base python:...` ({err}).") from err
    factory = getattr(module, function_name, None)
    if not callable(factory):
        raise ConfigError(f"{module_name!r} has no callable {function_name!r}; pass `python:module:factory`.")
    return factory(task)


def _bc_source(run_dir: Path, task: str | None) -> BaseSource:
    info = read_run_info(run_dir)
    if info["kind"] != "bc":
        raise ConfigError(f"`--base {run_dir}` is a {info['kind']!r} run; pass a run of `rrlfd train-bc`.")
    if task is not None and get_task(task).name != info["task"]:
        raise ConfigError(
            f"the BC run {run_dir} was trained on {info['task']!r}, not {task!r}; fix `--task`."
        )
    resolved = Path(run_dir).resolve()
    factory = functools.partial(load_bc_policy, resolved)
    return BaseSource(str(resolved), info["task"], factory, dict(info.get("env", {})))


def _scripted_source(spec: str, task: str) -> BaseSource:
    noise_text = spec[len(SCRIPTED) :].removeprefix(":") or "0"
    try:
        noise = float(noise_text)
    except ValueError:
        raise ConfigError(f"`--base {spec}`: the noise must be a number, as in `scripted:0.5`.") from None
    if noise < 0:
        raise ConfigError(f"`--base {spec}`: the noise must be >= 0.")
    factory = functools.partial(ScriptedBase, task, action_noise=noise)
    return BaseSource(spec, task, factory, dict(factory().env_kwargs))


def _python_source(spec: str, task: str) -> BaseSource:
    target = spec[len(PYTHON_PREFIX) :]
    module_name, _, function_name = target.rpartition(":")
    if not module_name or not function_name:
        raise ConfigError(f"`--base {spec}` must read `python:package.module:factory`.")
    factory = functools.partial(_user_base, module_name, function_name, task)
    return BaseSource(spec, task, factory, dict(getattr(factory(), "env_kwargs", {})))


def _none_source(spec: str, task: str) -> BaseSource:
    size_text = spec[len(NONE_BASE) :].removeprefix(":")
    if size_text and not size_text.isdigit():
        raise ConfigError(
            f"`--base {spec}`: the camera size must be a whole number of pixels, as in `none:64`."
        )
    factory = functools.partial(NullBase, task, int(size_text) if size_text else None)
    return BaseSource(spec, task, factory, null_env_kwargs(int(size_text) if size_text else None))


def _names_a_script_or_factory(spec: str) -> bool:
    return spec in (SCRIPTED, NONE_BASE) or spec.startswith((SCRIPTED + ":", PYTHON_PREFIX, NONE_BASE + ":"))


def parse_base(spec: str, task: str | None = None) -> BaseSource:
    """Resolve a base spec (see the module docstring) for ``task``.

    Raises:
        ConfigError: an unknown spec, a missing ``--task`` for a base that is not a run, or a BC run of
            another task.
    """
    if spec.startswith(BC_PREFIX):
        return _bc_source(Path(spec[len(BC_PREFIX) :]), task)
    if _names_a_script_or_factory(spec):
        if task is None:
            raise ConfigError(f"`--base {spec}` needs `--task`.")
        name = get_task(task).name
        if spec.split(":")[0] == NONE_BASE:
            return _none_source(spec, name)
        return _python_source(spec, name) if spec.startswith(PYTHON_PREFIX) else _scripted_source(spec, name)
    if Path(spec).is_dir():
        return _bc_source(Path(spec), task)
    if "/" in spec:  # a path (`--bc RUN_DIR`) that is not there
        raise ConfigError(f"no BC run at {spec}; pass the directory of a `rrlfd train-bc` run.")
    raise ConfigError(
        f"unknown base {spec!r}; pass `bc:RUN_DIR`, `scripted[:NOISE]`, `none[:SIZE]` or "
        "`python:package.module:factory`."
    )


def _object_source(base: BasePolicy, task: str) -> BaseSource:
    # Each caller gets its own copy: a base keeps per-episode state.
    return BaseSource("None", get_task(task).name, functools.partial(copy.deepcopy, base), {})


def base_source(base: BasePolicy | str, task: str | None) -> BaseSource:
    """A base given in Python (an object, or a spec string) as a ``BaseSource``."""
    if isinstance(base, str):
        return parse_base(base, task)
    if task is None:
        raise ConfigError("a base given as an object needs its `task`.")
    return _object_source(base, task)


def residual_base_factory(run_dir: Path) -> Callable[[], BasePolicy]:
    """The factory of the base a residual run was trained on, from its checkpoint's ``base_run``.

    Raises:
        DataError: the run was trained on a base built in Python (nothing records how to rebuild it).
        MissingFileError: the BC run it names is gone.
    """
    meta = read_residual_metadata(run_dir)
    base_id = meta.get("base_run")
    if base_id in (None, "None"):
        raise DataError(
            f"{run_dir} was trained on a base built in Python; load it with "
            "`rrlfd.rl.residual.load_residual_policy(run_dir, base_factory)`."
        )
    if not (_names_a_script_or_factory(base_id) or Path(base_id).is_dir()):
        raise MissingFileError(
            f"the base run {base_id} of {run_dir} does not exist any more; the residual needs its base."
        )
    return parse_base(base_id, meta["task"]).factory


def describe_run(run_dir: Path) -> dict[str, Any]:
    """What a run's policy is, for summaries: its kind and, for a residual, its inputs, learner and base."""
    kind = read_run_info(run_dir)["kind"]
    if kind == "bc":
        return {"kind": kind}
    meta = read_residual_metadata(run_dir)
    inputs = meta.get("residual_inputs")
    if inputs is None:  # checkpoints before the field was written
        cfg = ResidualConfig(
            visible_state=meta.get("visible_state", "robot"), base_features=meta.get("base_features", True)
        )
        inputs = describe_inputs(cfg)
    return {
        "kind": kind,
        "method": meta.get("method", "residual"),  # checkpoints before the baselines: the residual
        "residual_inputs": inputs,
        "learner": meta.get("learner", "dmpo"),
        "base_run": meta["base_run"],
    }


def load_run_policy(run_dir: Path) -> Policy:
    """Load the deterministic policy of a BC or residual run (what ``rrlfd eval`` evaluates)."""
    if read_run_info(run_dir)["kind"] == "bc":
        return load_bc_policy(Path(run_dir))
    return load_residual_policy(Path(run_dir), residual_base_factory(run_dir))


def resolve_policy(
    policy: str, task: str | None, expert: Path | None = None
) -> tuple[str, PolicyFactory, dict[str, Any]]:
    """Resolve a `--policy` argument.

    Args:
        policy: ``"expert"`` or the path of a run directory.
        task: the task (required for ``expert``; checked against the run's task otherwise).
        expert: the expert policy file (Adroit experts).

    Returns:
        (task, a picklable policy factory, the env keyword arguments the policy needs).
    """
    if policy == "expert":
        if task is None:
            raise ConfigError("`--policy expert` needs `--task`.")
        from rrlfd.experts import make_expert

        spec = get_task(task)
        make_expert(spec.name, expert)  # fail early (missing file, wrong task) before starting workers
        return spec.name, functools.partial(make_expert, spec.name, expert), {}
    run_dir = Path(policy)
    info = read_run_info(run_dir)
    run_task = info["task"]
    if task is not None and get_task(task).name != run_task:
        raise ConfigError(
            f"run {run_dir} was trained on task {run_task!r}, not {task!r}; drop `--task` or fix it."
        )
    return run_task, functools.partial(load_run_policy, run_dir), dict(info.get("env", {}))
