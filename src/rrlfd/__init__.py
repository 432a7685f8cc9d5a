"""rrlfd: Residual Reinforcement Learning from Demonstrations (Alakuijala et al., 2021) in PyTorch.

Importing the package registers its tasks with Gymnasium (``gym.make("rrlfd/UR5Pick-v0")``); torch and the
simulators load only when an env is made or one of the names in ``__all__`` is first used.
"""

from __future__ import annotations

from typing import Any

from rrlfd.envs import TASKS, make_env  # registers the tasks with Gymnasium

__version__ = "0.1.0"

__all__ = [
    "TASKS",
    "BCConfig",
    "BaseOutput",
    "BasePolicy",
    "DMPOConfig",
    "EvalConfig",
    "ResidualConfig",
    "ScriptedBase",
    "__version__",
    "evaluate_policy",
    "load_bc_policy",
    "load_run_policy",
    "make_env",
    "parse_base",
    "train_residual",
]


def __getattr__(name: str) -> Any:
    """Import the public names that need torch on first use (PEP 562), so that `import rrlfd` stays cheap."""
    if name in ("BaseOutput", "BasePolicy"):
        from rrlfd import base_policy as module
    elif name in ("BCConfig", "load_bc_policy"):
        from rrlfd import bc as module
    elif name == "DMPOConfig":
        from rrlfd.rl import dmpo as module
    elif name in ("ResidualConfig", "ScriptedBase"):
        from rrlfd.rl import residual as module
    elif name in ("EvalConfig", "evaluate_policy"):
        from rrlfd.eval import protocol as module
    elif name in ("parse_base", "load_run_policy"):
        from rrlfd import policies as module
    elif name == "train_residual":
        from rrlfd.experiments import pipeline as module
    else:
        raise AttributeError(f"module 'rrlfd' has no attribute {name!r}")
    value = getattr(module, name)
    globals()[name] = value
    return value
