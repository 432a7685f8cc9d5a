"""The paper's methods as named settings of the one RL loop: the residual and the baselines beside it.

Every method is the same learner (DMPO), replay, actors and evaluation; a method is a handful of
``ResidualConfig`` (and DMPO) fields and the kind of base it starts from, as the original's flags were
(``predict_residual``, ``init_from_bc``, ``rl_observation_network``, ``residual_visible_state``;
docs/original.md §7), so that a comparison differs in one thing only.

- ``residual`` (RRLfD): on a BC base, sees the base action, the frozen BC features and the robot state;
  outputs a correction of the base action.
- ``finetune-frozen``: on a BC base, sees the frozen BC features and the robot state (the BC head's inputs);
  outputs the action, starting as the BC head.
- ``finetune-full``: on a BC base, sees the camera frames through a copy of the BC encoder (trained) and the
  robot state; outputs the action, starting as the BC policy.
- ``scratch-image``: no base; the camera frames through a fresh DrQ encoder and the robot state.
- ``scratch-state``: no base; the robot state and the object positions (Adroit: its full state).

The input ablations are flags on top (``visible_state none``: no robot state; BC's own ``inputs``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal

from rrlfd.errors import ConfigError
from rrlfd.rl.dmpo.config import DMPOConfig
from rrlfd.rl.residual.config import ResidualConfig, method_name

MethodName = Literal["residual", "finetune-frozen", "finetune-full", "scratch-image", "scratch-state"]


@dataclass(frozen=True)
class Method:
    """A named method: the settings it fixes and the base it starts from.

    Args:
        base: ``bc`` (a BC run) or ``none`` (RL from scratch).
        residual: ``ResidualConfig`` fields it sets.
        dmpo: ``DMPOConfig`` fields it sets.
        camera: whether its envs need the camera (from scratch: the frames are its only image input).
    """

    base: Literal["bc", "none"]
    residual: dict[str, Any] = field(default_factory=dict)
    dmpo: dict[str, Any] = field(default_factory=dict)
    camera: bool = True


METHODS: dict[str, Method] = {
    "residual": Method("bc"),
    "finetune-frozen": Method("bc", {"predict_residual": False, "init_from_bc": True}),
    "finetune-full": Method("bc", {"predict_residual": False, "init_from_bc": True, "encoder": "bc"}),
    "scratch-image": Method("none", {"predict_residual": False, "encoder": "drq"}),
    "scratch-state": Method(
        "none", {"predict_residual": False, "visible_state": "full", "base_features": False}, camera=False
    ),
}
"""The methods by the name ``rrlfd train-rl --method`` takes."""

__all__ = ["METHODS", "Method", "MethodName", "apply_method", "get_method", "method_name"]


def get_method(name: str) -> Method:
    """The method ``name``; raises ``ConfigError`` listing the known ones."""
    if name not in METHODS:
        raise ConfigError(f"unknown method {name!r}; choose one of: {', '.join(METHODS)}.")
    return METHODS[name]


def apply_method(name: str, residual: ResidualConfig, dmpo: DMPOConfig) -> tuple[ResidualConfig, DMPOConfig]:
    """``residual`` and ``dmpo`` with the fields method ``name`` fixes."""
    method = get_method(name)
    return dataclasses.replace(residual, **method.residual), dataclasses.replace(dmpo, **method.dmpo)
