"""Scripted UR5 experts: the trapezoidal profile, the Policy contract, success and determinism."""

import numpy as np
import pytest

from rrlfd import keys as rk
from rrlfd.envs import make_env, run_episode
from rrlfd.errors import ConfigError
from rrlfd.experts import make_expert
from rrlfd.experts.scripted import ScriptedExpert, make_scripted_expert, trapezoidal_velocities

_MOVE_TOLERANCE = 1e-3  # metres


@pytest.mark.parametrize(
    "displacement", [np.array([0.3, -0.1, 0.05]), np.array([0.0, 0.0, 0.01]), np.array([0.02, 0.0, 0.0])]
)
def test_trapezoidal_profile(displacement):
    speed, dt = 0.075, 0.1
    velocities = trapezoidal_velocities(displacement, speed, dt)
    norms = np.linalg.norm(velocities, axis=1)
    assert norms.max() <= speed + 1e-12 and norms[-1] == pytest.approx(0.0, abs=1e-12)
    # Every velocity points along the displacement, and the profile moves the tool all the way but for the
    # sampling of the ramps: measured 0, 0.63 and 0.31 mm short on these three moves. 1 mm still catches a
    # lost cruise step (7.5 mm) and any lost step of the two short moves (at least 1.25 mm short then).
    np.testing.assert_allclose(np.cross(velocities, displacement), 0.0, atol=1e-12)
    np.testing.assert_allclose(velocities.sum(axis=0) * dt, displacement, rtol=0, atol=_MOVE_TOLERANCE)
    t_dec = np.linalg.norm(displacement) / speed
    assert len(velocities) == int(np.ceil((t_dec + min(1.0, t_dec)) / dt - 1e-9))
    assert np.all(np.diff(norms[: len(norms) // 2]) >= -1e-12)  # ramps up, then cruises


def test_trapezoidal_profile_of_no_motion_is_empty():
    assert trapezoidal_velocities(np.zeros(3), 0.1).shape == (0, 3)


@pytest.mark.parametrize(("task", "seeds"), [("pick", (0, 1, 2)), ("bowl", (0, 1)), ("push", (0, 1))])
def test_experts_succeed(task, seeds):
    env = make_env(task, image_size=None)
    expert = make_scripted_expert(task)
    for seed in seeds:
        result = run_episode(env, expert, seed)
        assert result.success and result.terminated, (task, seed, result.info)
    env.close()


def test_make_expert_builds_the_scripted_expert_for_ur5_tasks():
    assert isinstance(make_expert("pick"), ScriptedExpert)
    with pytest.raises(ConfigError, match="scripted expert"):
        make_expert("bowl", path="policy.pt")


def test_expert_trajectory_is_a_function_of_the_seed():
    env = make_env("bowl", image_size=32)
    expert = make_scripted_expert("bowl")

    def record(seed):
        steps = []
        run_episode(env, expert, seed, on_step=lambda obs, action, *rest: steps.append((obs, action)))
        return steps

    first = record(8)
    record(9)
    again = record(8)
    assert len(first) == len(again) > 50
    for (obs_a, act_a), (obs_b, act_b) in zip(first, again, strict=True):
        np.testing.assert_array_equal(act_a, act_b)
        np.testing.assert_array_equal(obs_a[rk.DEPTH], obs_b[rk.DEPTH])
        np.testing.assert_array_equal(obs_a[rk.TOOL_POSITION], obs_b[rk.TOOL_POSITION])
    env.close()


def test_script_end_holds_still_and_bowl_keeps_the_cube_in_the_bowl():
    env = make_env("bowl", image_size=None, end_on_success=False)
    expert = make_scripted_expert("bowl")
    obs, _ = env.reset(seed=4)
    expert.reset(env)
    grips, info = [], {}
    while not expert.finished:
        action = expert.act(obs)
        assert action.dtype == np.float32 and env.action_space.contains(action)
        grips.append(action[0])
        obs, _, terminated, truncated, info = env.step(action)
        assert not terminated and not truncated
    assert info[rk.INFO_SUCCESS] and not info[rk.INFO_GRASPED]  # released, resting in the bowl
    assert -2.0 in grips and grips[-2] == 2.0  # closed once, opened at the end of the script
    assert grips[-1] == 0.0  # the first action after the script: hold
    np.testing.assert_array_equal(expert.act(obs), np.zeros(4))
    assert expert.finished


def test_held_grip_command_carries_over_during_moves():
    env = make_env("pick", image_size=None)
    expert = make_scripted_expert("pick")
    obs, _ = env.reset(seed=0)
    expert.reset(env)
    actions = []
    while not expert.finished:
        actions.append(expert.act(obs))
        obs, _, terminated, _, _ = env.step(actions[-1])
        if terminated:
            break
    actions = np.array(actions)
    closing = np.flatnonzero(actions[:, 0] < 0)
    assert len(closing) >= 2 and np.all(actions[: closing[0], 0] == 0.0)
    lift = actions[closing[-1] + 1 :]
    assert np.all(lift[:, 0] == 0.0) and np.all(lift[:, 3] >= 0.0) and lift[:, 3].max() > 0.07
    env.close()


def test_expert_errors():
    with pytest.raises(ConfigError, match="no scripted expert"):
        make_scripted_expert("door")
    expert = make_scripted_expert("pick")
    with pytest.raises(RuntimeError, match="reset"):
        expert.act({})
    env = make_env("push", image_size=None)
    with pytest.raises(ConfigError, match="PickEnv"):
        expert.reset(env)
    env.close()
