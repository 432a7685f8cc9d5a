"""Residual actors in Ray actor processes: K actors of N envs each; the learner and replay stay on the driver.

Ray is the distributed engine (``pip install 'rrlfd[ray]'``). ``ray.init()`` joins the cluster named by
``RAY_ADDRESS`` (``ray start --head`` on one machine, ``ray start --address=HEAD:6379`` on the others), or
starts one on this machine. Each step the driver asks every actor for one step of its N envs and inserts
their transitions in actor order; new weights are put in the object store once and sent to every actor. Actor
k samples with its own seed and starts its episodes in its own seed range (``ActorSpec.for_actor``).
"""

from __future__ import annotations

from typing import Any

import torch

from rrlfd.errors import ConfigError
from rrlfd.rl.adders import TransitionBuffer
from rrlfd.rl.residual.actor import ActorSpec, EpisodeStats, ResidualActor


class _ActorProcess:
    """What runs in each Ray actor process: a ``ResidualActor`` writing into its own buffer."""

    def __init__(self, spec: ActorSpec) -> None:
        torch.set_num_threads(1)  # the process has one CPU of the cluster
        self.buffer = TransitionBuffer()
        self.actor: ResidualActor = spec.build(self.buffer)

    def step(self) -> tuple[dict[str, Any] | None, list[EpisodeStats]]:
        finished = self.actor.step()
        return self.buffer.drain(), finished

    def update_weights(self, state: dict[str, torch.Tensor]) -> None:
        self.actor.update_weights(state)

    def state_dict(self) -> dict[str, Any]:
        return self.actor.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> dict[str, Any] | None:
        self.actor.load_state_dict(state)
        return self.buffer.drain()

    def close(self) -> None:
        self.actor.close()


def _ray() -> Any:
    try:
        import ray
    except ImportError as error:
        raise ConfigError(
            "the Ray backend needs Ray: `pip install 'rrlfd[ray]'` (or use `--residual.backend local`)."
        ) from error
    return ray


class RayActors:
    """K residual actors in Ray actor processes, seen by the trainer as one actor of K·N envs.

    Args:
        spec: what each actor builds (``for_actor(k)`` gives actor k its seeds).
        num_actors: K.
        sink: where their transitions go (the trainer's buffer).
    """

    def __init__(self, spec: ActorSpec, num_actors: int, sink: TransitionBuffer) -> None:
        ray = _ray()
        if not ray.is_initialized():
            ray.init(log_to_driver=False)
        remote = ray.remote(num_cpus=1)(_ActorProcess)
        self._ray, self.sink = ray, sink
        self.actors = [remote.remote(spec.for_actor(k)) for k in range(num_actors)]
        self.num_envs = num_actors * spec.num_envs

    def step(self) -> list[EpisodeStats]:
        """One step of every actor's envs; their transitions go to the sink in actor order."""
        finished: list[EpisodeStats] = []
        for batch, episodes in self._ray.get([a.step.remote() for a in self.actors]):
            self.sink.add_batch(batch)
            finished.extend(episodes)
        return finished

    def update_weights(self, state: dict[str, torch.Tensor]) -> None:
        """Send the policy weights to every actor (queued behind its running step)."""
        ref = self._ray.put(state)
        for actor in self.actors:
            actor.update_weights.remote(ref)

    def state_dict(self) -> dict[str, Any]:
        """Each actor's state."""
        return {"actors": self._ray.get([a.state_dict.remote() for a in self.actors])}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore each actor (a run resumed with as many actors); their cut episodes go to the sink."""
        if len(state.get("actors", [])) != len(self.actors):
            raise ConfigError(
                f"the run was saved with {len(state.get('actors', []))} Ray actors; resume it with as many "
                f"(`--residual.actors`), not {len(self.actors)}."
            )
        refs = [a.load_state_dict.remote(s) for a, s in zip(self.actors, state["actors"], strict=True)]
        for batch in self._ray.get(refs):
            self.sink.add_batch(batch)

    def close(self) -> None:
        """Close the actors' envs and end the actor processes."""
        self._ray.get([a.close.remote() for a in self.actors])
        for actor in self.actors:
            self._ray.kill(actor)
        self.actors = []
