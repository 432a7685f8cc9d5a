"""N envs stepped together, in this process or in one spawned worker process per env.

Unlike Gymnasium's vector envs there is no autoreset: the caller resets each env with the seed it chooses
(training and evaluation both number their episodes' seeds), and steps any subset of the envs (an
evaluation's envs fall idle one by one as the seeds run out). Observations come back stacked, [M, ...] for the
M envs asked.

Shapes: M envs in a call, D action dims.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import gymnasium as gym
import numpy as np

T = TypeVar("T")

EnvFactory = Callable[[], gym.Env]
"""A picklable callable that builds one env (``functools.partial(make_env, task, **kwargs)``)."""

_SINGLE_THREAD_VARS = {"LP_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@contextlib.contextmanager
def single_threaded_children() -> Iterator[None]:
    """While open, processes started inherit one-thread OpenMP/MKL settings (this process is unchanged).

    Spawned workers share the cores with the parent's torch threads, so each takes one.
    """
    saved = {k: os.environ.get(k) for k in _SINGLE_THREAD_VARS}
    os.environ.update(_SINGLE_THREAD_VARS)
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


@dataclass
class StepBatch:
    """What stepping M envs gave.

    Args:
        obs: each key [M, ...], the observation after the step.
        rewards: [M] float32.
        terminated: [M] bool.
        truncated: [M] bool.
        infos: M info dicts.
    """

    obs: dict[str, np.ndarray]
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    infos: list[dict[str, Any]]


@dataclass(frozen=True)
class SpacesView:
    """What a worker's env shows the parent: its spaces (enough for a base policy's ``reset`` checks)."""

    observation_space: gym.Space
    action_space: gym.Space

    @property
    def unwrapped(self) -> SpacesView:
        """Itself: the live env lives in the worker."""
        return self


def is_stateless(policy: Any) -> bool:
    """Whether one instance of a policy or base serves a batch of envs (its ``stateless`` attribute)."""
    return bool(getattr(policy, "stateless", False))


class PerEnv(Generic[T]):
    """A policy or base for N envs: one instance for all when it is stateless (or N = 1), else one per env.

    Args:
        first: an instance already built (it decides which case this is).
        make: builds the other instances.
        num_envs: N.
    """

    def __init__(self, first: T, make: Callable[[], T], num_envs: int) -> None:
        self.stateless = is_stateless(first) or num_envs == 1
        self.instances = [first] if self.stateless else [first] + [make() for _ in range(num_envs - 1)]

    def __getitem__(self, index: int) -> T:
        """The instance of env ``index``."""
        return self.instances[0 if self.stateless else index]


def stack_observations(observations: Sequence[dict[str, Any]]) -> dict[str, np.ndarray]:
    """M observations → one dict of [M, ...] arrays."""
    return {key: np.stack([np.asarray(obs[key]) for obs in observations]) for key in observations[0]}


def _worker_main(conn: Any, make_env: EnvFactory) -> None:
    """A worker's loop: build the env, then answer ``reset``/``step``/``close`` until closed."""
    env = None
    try:
        env = make_env()
        conn.send(("ok", (env.observation_space, env.action_space)))
        while True:
            command, arg = conn.recv()
            if command == "reset":
                conn.send(("ok", env.reset(seed=arg)[0]))
            elif command == "step":
                conn.send(("ok", env.step(arg)))
            else:
                break
    except (EOFError, KeyboardInterrupt):
        pass
    except Exception:  # noqa: BLE001 - the parent re-raises it with the worker's traceback
        conn.send(("error", traceback.format_exc()))
    finally:
        if env is not None:
            env.close()
        conn.close()


class EnvPool:
    """``num_envs`` envs built by ``make_env``, stepped in this process or in worker processes.

    Args:
        make_env: builds one env (picklable when ``processes``).
        num_envs: N.
        processes: one spawned worker process per env (spawn, not fork: the parent may hold torch/OpenMP
            threads and a simulator connection); False steps them here, one after the other.
    """

    def __init__(self, make_env: EnvFactory, num_envs: int, processes: bool = False) -> None:
        if num_envs < 1:
            raise ValueError(f"an env pool needs at least one env; got num_envs={num_envs}.")
        self.num_envs, self.processes = num_envs, processes
        self.envs: list[gym.Env] = []
        self._conns: list[Any] = []
        self._procs: list[Any] = []
        if processes:
            self._start_workers(make_env)
        else:
            self.envs = [make_env() for _ in range(num_envs)]
            self.observation_space = self.envs[0].observation_space
            self.action_space = self.envs[0].action_space

    def _start_workers(self, make_env: EnvFactory) -> None:
        ctx = mp.get_context("spawn")
        with single_threaded_children():
            for _ in range(self.num_envs):
                parent, child = ctx.Pipe()
                proc = ctx.Process(target=_worker_main, args=(child, make_env), daemon=True)
                proc.start()
                child.close()
                self._conns.append(parent)
                self._procs.append(proc)
        spaces = [self._receive(i) for i in range(self.num_envs)]
        self.observation_space, self.action_space = spaces[0]

    def env_view(self, index: int) -> gym.Env | SpacesView:
        """Env ``index`` itself (in this process) or a view of its spaces (in a worker)."""
        if self.processes:
            return SpacesView(self.observation_space, self.action_space)
        return self.envs[index]

    def _receive(self, index: int) -> Any:
        try:
            status, payload = self._conns[index].recv()
        except EOFError as error:
            raise RuntimeError(f"env worker {index} died; see its output above.") from error
        if status == "error":
            raise RuntimeError(f"env worker {index} failed:\n{payload}")
        return payload

    def _call(self, command: str, indices: Sequence[int], args: Sequence[Any]) -> list[Any]:
        if not self.processes:
            if command == "reset":
                return [self.envs[i].reset(seed=a)[0] for i, a in zip(indices, args, strict=True)]
            return [self.envs[i].step(a) for i, a in zip(indices, args, strict=True)]
        for i, arg in zip(indices, args, strict=True):  # all workers run at once
            self._conns[i].send((command, arg))
        return [self._receive(i) for i in indices]

    def reset(self, indices: Sequence[int], seeds: Sequence[int]) -> dict[str, np.ndarray]:
        """Reset envs ``indices`` with ``seeds``; returns their first observations, [M, ...] per key."""
        return stack_observations(self._call("reset", indices, [int(s) for s in seeds]))

    def step(self, indices: Sequence[int], actions: np.ndarray) -> StepBatch:
        """Step envs ``indices`` with ``actions`` [M, D] (row m for env ``indices[m]``)."""
        results = self._call("step", indices, list(np.asarray(actions, np.float32)))
        obs, rewards, terminated, truncated, infos = zip(*results, strict=True)
        return StepBatch(
            obs=stack_observations(obs),
            rewards=np.asarray(rewards, np.float32),
            terminated=np.asarray(terminated, bool),
            truncated=np.asarray(truncated, bool),
            infos=[dict(info) for info in infos],
        )

    def close(self) -> None:
        """Close every env and stop the workers."""
        for env in self.envs:
            env.close()
        self.envs = []
        for conn in self._conns:
            with contextlib.suppress(OSError, BrokenPipeError):
                conn.send(("close", None))
            conn.close()
        for proc in self._procs:
            proc.join(timeout=10)
            if proc.is_alive():
                proc.terminate()
        self._conns, self._procs = [], []

    def __enter__(self) -> EnvPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
