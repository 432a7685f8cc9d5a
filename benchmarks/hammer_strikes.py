"""Where a Hammer policy's episodes fail: its grip, the lift, the strike and the nail, over held-out states.

Per episode: the palm's distance to the hammer (closest, and held over steps 50-100), the hammer's highest
point, the head's closest approach to the nail and how far the nail is driven (metres), averaged over
held-out states (seeds 5000 on); `nail_moved` counts the episodes whose nail moved at all.

The sparse success (nail within 1 cm of its goal for 25 steps) says only that an episode failed; these say
where. Prints one JSON line per policy.

    MUJOCO_GL=egl python benchmarks/hammer_strikes.py --episodes 20 expert runs/bc_hammer
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from rrlfd.envs.registry import make_env
from rrlfd.errors import report_errors
from rrlfd.policies import resolve_policy

_EXPERT = Path(__file__).resolve().parents[2] / "shared" / "data" / "adroit" / "hammer-v0.pickle"
_GRIP_WINDOW = slice(50, 100)  # the expert holds the hammer raised over these steps


def _episode(env, policy, seed: int) -> dict[str, float]:
    """One episode's geometry, in metres: [T, 4] of grip, hammer height, head-to-nail, nail-to-goal."""
    obs, info = env.reset(seed=seed)
    policy.reset(env)
    scene, rows = env.unwrapped, []
    sim, data = scene._sim, scene.data
    terminated = truncated = False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        grip = np.linalg.norm(data.site_xpos[sim.S_grasp_site_id] - data.xpos[sim.obj_body_id])
        head_to_nail = np.linalg.norm(
            data.site_xpos[sim.tool_site_id] - data.site_xpos[sim.target_obj_site_id]
        )
        rows.append((grip, data.xpos[sim.obj_body_id][2], head_to_nail, scene._nail_to_goal()))
    track = np.asarray(rows)
    return {
        "success": float(bool(info.get("success"))),
        "grip_closest": float(track[:, 0].min()),
        "grip_held": float(track[_GRIP_WINDOW, 0].mean()),
        "hammer_height_max": float(track[:, 1].max()),
        "head_to_nail_min": float(track[:, 2].min()),
        "nail_to_goal_start": float(track[0, 3]),
        "nail_to_goal_min": float(track[:, 3].min()),
    }


def measure(policy_arg: str, episodes: int, expert: Path = _EXPERT) -> dict[str, object]:
    """Mean geometry of ``episodes`` held-out episodes of ``policy_arg`` (``expert`` or a run directory)."""
    expert_file = expert if policy_arg == "expert" else None
    task, factory, env_kwargs = resolve_policy(policy_arg, "hammer", expert_file)
    env, policy = make_env(task, **env_kwargs), factory()
    try:
        per_episode = [_episode(env, policy, 5000 + i) for i in range(episodes)]
    finally:
        env.close()
    moved = [e["nail_to_goal_start"] - e["nail_to_goal_min"] > 1e-3 for e in per_episode]
    means = {k: round(float(np.mean([e[k] for e in per_episode])), 4) for k in per_episode[0]}
    return {"policy": policy_arg, "episodes": episodes, **means, "nail_moved": int(sum(moved))}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("policies", nargs="+", help="`expert` or a Hammer BC / residual run directory")
    parser.add_argument("--episodes", type=int, default=20, help="held-out states, seeds 5000 on")
    parser.add_argument("--expert", type=Path, default=_EXPERT, help="hand_dapg's hammer-v0.pickle")
    args = parser.parse_args(argv)

    def report() -> None:
        for policy_arg in args.policies:
            print(json.dumps(measure(policy_arg, args.episodes, args.expert)), flush=True)

    return report_errors(report)


if __name__ == "__main__":
    sys.exit(main())
