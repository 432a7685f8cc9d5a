"""The UR5 tasks in PyBullet: API contract, determinism, control, grasping, rewards, cameras, sim state."""

import warnings

import numpy as np
import pybullet as p
import pytest
from gymnasium.utils.env_checker import check_env

from rrlfd import keys as rk
from rrlfd.envs import get_task, make_env, run_episode, stage_names
from rrlfd.envs.ur5 import (
    DEFAULT_VIEWPOINT,
    BowlEnv,
    PickEnv,
    PushEnv,
    UR5EnvConfig,
    Viewpoint,
    depth_to_uint8,
    sample_viewpoints,
    scene,
    tasks,
)
from rrlfd.envs.ur5 import robot as R
from rrlfd.envs.ur5.kinematics import UR5Kinematics, quaternion_matrix
from rrlfd.envs.ur5.model import INITIAL_JOINTS
from rrlfd.envs.ur5.rewards import bowl_dense_reward, pick_dense_reward, push_dense_reward
from rrlfd.errors import ConfigError
from rrlfd.experts import make_expert

TASKS = ("pick", "bowl", "push")
CLASSES = {"pick": PickEnv, "bowl": BowlEnv, "push": PushEnv}


@pytest.fixture
def pick():
    env = PickEnv(image_size=None)
    yield env
    env.close()


def _lift_closed(env, steps=40):
    """Close the (empty) gripper while moving the tool up; returns the last observation."""
    obs = None
    for _ in range(steps):
        obs, *_ = env.step(np.array([-2.0, 0.0, 0.0, env.max_linear_velocity]))
    return obs


# ----------------------------------------------------------------------------------------------------
# API contract.


@pytest.mark.parametrize("task", TASKS)
def test_gymnasium_check_env_passes(task):
    env = make_env(task, image_size=32, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # only Gymnasium's generic advice on unbounded / unnormalized boxes
        check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("task", TASKS)
def test_observations_match_the_space_and_the_task_spec(task):
    env = make_env(task, image_size=32, rgb=True)
    obs, info = env.reset(seed=0)
    spec = get_task(task)
    expected = {rk.DEPTH, rk.RGB, *spec.proprio_keys, *spec.full_state_keys}
    assert set(obs) == expected == set(env.observation_space.spaces)
    assert obs[rk.DEPTH].shape == (32, 32) and obs[rk.DEPTH].dtype == np.uint8
    assert obs[rk.RGB].shape == (32, 32, 3) and obs[rk.RGB].dtype == np.uint8
    for key in (*spec.proprio_keys, *spec.full_state_keys):
        assert obs[key].dtype == np.float32 and obs[key].ndim == 1
    assert obs[rk.GRIP_STATE].shape == (1,) and obs[rk.TOOL_POSITION].shape == (3,)
    assert env.observation_space.contains(obs)
    first = stage_names(task)[0]
    assert info == {rk.INFO_SUCCESS: False, rk.INFO_GRASPED: False, rk.INFO_FAILURE: "", rk.INFO_STAGE: first}
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs) and isinstance(reward, float)
    assert env.action_space.shape == (spec.action_dim,)
    env.close()


def test_state_only_env_has_no_camera(pick):
    obs, _ = pick.reset(seed=0)
    assert rk.DEPTH not in obs and rk.RGB not in obs
    with pytest.raises(ValueError, match="no camera"):
        pick.render_views([DEFAULT_VIEWPOINT])


@pytest.mark.parametrize(("task", "speed"), [("pick", 0.075), ("bowl", 0.1), ("push", 0.1)])
def test_action_space_has_the_task_speed_limit(task, speed):
    env = CLASSES[task](image_size=None)
    np.testing.assert_allclose(env.action_space.low, [-2, -speed, -speed, -speed])
    np.testing.assert_allclose(env.action_space.high, [2, speed, speed, speed])
    env.close()


@pytest.mark.parametrize(
    ("action", "match"),
    [
        (np.zeros(3), r"expected shape \[4\]"),
        (np.zeros((1, 4)), r"expected shape \[4\]"),
        (np.array([0.0, np.nan, 0.0, 0.0]), "finite"),
        (np.array([np.inf, 0.0, 0.0, 0.0]), "finite"),
    ],
)
def test_bad_actions_raise_a_clear_value_error(pick, action, match):
    pick.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        pick.step(action)


def test_actions_are_clipped_to_the_space(pick):
    pick.reset(seed=1)
    start = pick.tool_target
    pick.step(np.array([0.0, 0.0, 10.0, 0.0]))  # 10 m/s asked, 0.075 m/s allowed
    np.testing.assert_allclose(pick.tool_target - start, [0.0, 0.0075, 0.0], atol=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"image_size": 0}, "image_size"),
        ({"image_size": None, "rgb": True}, "rgb=True"),
        ({"reward": "shaped"}, "reward"),
        ({"dense_reward_type": 3}, "dense_reward_type"),
        ({"dense_reward_multiplier": float("nan")}, "dense_reward_multiplier"),
        ({"ik_substeps": 5}, "ik_substeps"),
        ({"render_size": -1}, "render_size"),
    ],
)
def test_bad_options_raise_config_errors(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        UR5EnvConfig(**kwargs)


def test_bad_render_mode_and_friction_raise():
    with pytest.raises(ConfigError, match="render_mode"):
        PickEnv(image_size=None, render_mode="human")
    with pytest.raises(ConfigError, match="lateral_friction"):
        PushEnv(image_size=None, lateral_friction=0.0)


def test_close_twice_and_use_after_close(pick):
    pick.reset(seed=0)
    pick.close()
    pick.close()
    with pytest.raises(RuntimeError, match="closed"):
        pick.reset(seed=0)


# ----------------------------------------------------------------------------------------------------
# Determinism.


@pytest.mark.parametrize("task", TASKS)
def test_same_seed_gives_the_same_episode_after_other_seeds(task):
    env = make_env(task, image_size=32)
    actions = [env.action_space.sample() for _ in range(5)]

    def rollout(seed):
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for action in actions:
            out.append(env.step(action)[0])
        return out

    first = rollout(5000)
    other = rollout(5001)
    again = rollout(5000)
    assert not np.array_equal(first[0][rk.TOOL_POSITION], other[0][rk.TOOL_POSITION])
    for a, b in zip(first, again, strict=True):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
    env.close()


def test_a_fresh_instance_reproduces_the_episode():
    one, two = PickEnv(image_size=32), PickEnv(image_size=32)
    obs_one, _ = one.reset(seed=7)
    two.reset(seed=3)
    obs_two, _ = two.reset(seed=7)
    for key in obs_one:
        np.testing.assert_array_equal(obs_one[key], obs_two[key])
    one.close()
    two.close()


def test_reset_randomizes_the_scene_within_the_spec_ranges():
    env = BowlEnv(image_size=None)
    sizes, scales = [], []
    for seed in range(8):
        env.reset(seed=seed)
        sizes.append(env.cube_size)
        scales.append(env.bowl_geometry.diameter / env.bowl_model_diameter)
        tool = env.tool_position
        assert np.all(tool >= env.workspace[0] + 0.05 - 1e-6) and np.all(
            tool <= env.workspace[1] - 0.05 + 1e-6
        )
        gap = np.linalg.norm(env.cube_position[:2] - env.bowl_position[:2])
        assert gap > env.bowl_geometry.diameter / 2 + env.cube_size / 2  # placed without overlap
    assert min(sizes) >= 0.04 and max(sizes) <= 0.065 and np.ptp(sizes) > 0.005
    assert min(scales) >= 0.2 - 1e-9 and max(scales) <= 0.26 + 1e-9
    env.close()


def _record_cages(monkeypatch) -> list[tuple[float, np.ndarray, list[np.ndarray]]]:
    """Record each reset's cage: the drawn scale and origin, and the corners [C, 3] of each wall it built.

    PyBullet does not give a visual mesh's vertices back, so they are read where the walls hand them over.
    """
    cages = []
    create_visual = p.createVisualShape

    def recording_add_cage(client, rng):
        walls = []

        def recording_create_visual(shape_type, *args, **kwargs):
            walls.append(np.array(kwargs["vertices"]))
            return create_visual(shape_type, *args, **kwargs)

        with monkeypatch.context() as inner:
            inner.setattr(p, "createVisualShape", recording_create_visual)
            scale, origin = scene.add_cage(client, rng)
        cages.append((scale, origin, walls))
        return scale, origin

    monkeypatch.setattr(tasks, "add_cage", recording_add_cage)
    return cages


def _visual_only_bodies(env) -> list[int]:
    client = env.client
    bodies = [
        p.getBodyUniqueId(i, physicsClientId=client) for i in range(p.getNumBodies(physicsClientId=client))
    ]
    return [b for b in bodies if not p.getCollisionShapeData(b, -1, physicsClientId=client)]


def test_the_cage_walls_are_drawn_from_the_reset_seed_within_the_spec_ranges(monkeypatch):
    cages = _record_cages(monkeypatch)
    env = PickEnv(image_size=None)
    for seed in (*range(8), 3):
        env.reset(seed=seed)
        # The three walls are in the scene, visual only (nothing collides with them).
        assert len(_visual_only_bodies(env)) == 3
    assert len(cages) == 9
    scales = np.array([scale for scale, _, _ in cages])
    origins = np.stack([origin for _, origin, _ in cages])
    # docs/original.md §3.1.3: scale U[0.45, 0.7], origin U[0, 0.05]^3 + (0, 0, 0.2).
    assert np.all((0.45 <= scales) & (scales <= 0.7)) and np.ptp(scales) > 0.1
    low, high = np.array([0.0, 0.0, 0.2]), np.array([0.05, 0.05, 0.25])
    assert np.all((low <= origins) & (origins <= high)) and np.all(np.ptp(origins, axis=0) > 0.02)
    for scale, origin, walls in cages:
        # Walls at +-scale from the origin: the back one at x = origin_x - scale, the sides at
        # y = origin_y -+ scale (the fourth, between the camera and the robot, is never drawn).
        assert len(walls) == 3
        planes = set()
        for corners in walls:
            axis = next(a for a in (0, 1) if np.ptp(corners[:, a]) < 1e-12)
            planes.add((axis, round(float(corners[0, axis]), 9)))
        expected = {(0, origin[0] - scale), (1, origin[1] - scale), (1, origin[1] + scale)}
        assert planes == {(axis, round(float(value), 9)) for axis, value in expected}
    # Each seed draws its own cage, and the same seed the same one after other seeds.
    assert len(set(scales[:8])) == 8
    assert scales[8] == scales[3]
    np.testing.assert_array_equal(origins[8], origins[3])
    for before, again in zip(cages[3][2], cages[8][2], strict=True):
        np.testing.assert_array_equal(before, again)
    env.close()


# ----------------------------------------------------------------------------------------------------
# Control.


def test_kinematics_match_pybullet_and_inverse_inverts_forward(pick):
    pick.reset(seed=0)
    kin = UR5Kinematics()
    rng = np.random.default_rng(0)
    ids = pick._ids
    for _ in range(20):
        q = INITIAL_JOINTS + rng.uniform(-0.7, 0.7, size=6)
        pick.arm.set_joints(q, np.zeros(6))
        link = p.getLinkState(
            ids.body, ids.tool_link, computeForwardKinematics=1, physicsClientId=pick.client
        )
        pose = kin.forward(q)
        np.testing.assert_allclose(pose[:3, 3], link[4], atol=1e-6)
        np.testing.assert_allclose(pose[:3, :3], quaternion_matrix(link[5]), atol=1e-6)
        solved = kin.inverse(pose[:3, 3], pose[:3, :3], q + rng.uniform(-0.02, 0.02, size=6))
        np.testing.assert_allclose(kin.forward(solved), pose, atol=1e-9)
    assert kin.inverse(np.array([2.0, 0.0, 0.1]), kin.forward(INITIAL_JOINTS)[:3, :3], INITIAL_JOINTS) is None


@pytest.mark.parametrize("ik_substeps", [24, 1])
def test_tool_tracks_a_straight_line_and_keeps_pointing_down(ik_substeps):
    env = PickEnv(image_size=None, ik_substeps=ik_substeps)
    env.reset(seed=2)
    start = env.tool_target
    velocity = np.array([0.05, -0.03, 0.02])
    for step in range(1, 16):
        obs, *_ = env.step(np.array([0.0, *velocity]))
        np.testing.assert_allclose(env.tool_target, start + velocity * 0.1 * step, atol=1e-9)
        assert np.linalg.norm(obs[rk.TOOL_POSITION] - env.tool_target) < 1e-3
    np.testing.assert_allclose(obs[rk.LINEAR_VELOCITY], velocity, atol=2e-3)
    state = p.getLinkState(env._ids.body, env._ids.tool_link, physicsClientId=env.client)
    np.testing.assert_allclose(quaternion_matrix(state[5])[:, 2], [0, 0, -1], atol=1e-3)
    env.close()


def test_out_of_workspace_targets_are_held(pick):
    pick.reset(seed=4)
    for _ in range(60):
        obs, *_ = pick.step(np.array([0.0, 0.075, 0.0, 0.075]))  # up and towards +x, past both bounds
    high = pick.workspace[1]
    assert pick.tool_target[2] <= high[2] and pick.tool_target[2] > high[2] - 0.075 * R.SIM_DT - 1e-9
    assert pick.tool_target[0] <= high[0]
    assert np.all(obs[rk.TOOL_POSITION] <= high + 1e-3)
    assert pick.arm.num_rejected > 0
    held = pick.tool_target
    pick.step(np.array([0.0, 0.075, 0.0, 0.075]))
    np.testing.assert_allclose(pick.tool_target, held)


def test_blocked_arm_fails_with_joint_error_too_large(pick):
    pick.reset(seed=0)
    _lift_closed(pick)
    tool = pick.tool_position
    p.resetBasePositionAndOrientation(
        pick.cube, (tool[0], tool[1], pick.cube_size / 2), (0, 0, 0, 1), physicsClientId=pick.client
    )
    for _ in range(80):
        obs, reward, terminated, truncated, info = pick.step(np.array([0.0, 0.0, 0.0, -0.075]))
        if terminated:
            break
    assert terminated and not truncated and not info[rk.INFO_SUCCESS]
    assert info[rk.INFO_FAILURE] == "Joint error too large."


# ----------------------------------------------------------------------------------------------------
# Gripper and grasp.


def test_gripper_state_and_velocity_signals(pick):
    obs, _ = pick.reset(seed=0)
    assert obs[rk.GRIP_STATE][0] == 0.0 and obs[rk.GRIP_VELOCITY][0] == 2.0
    obs, *_ = pick.step(np.array([-1.5, 0.0, 0.0, 0.0]))
    assert obs[rk.GRIP_VELOCITY][0] == -1.5 and 0.0 < obs[rk.GRIP_STATE][0] < 0.2
    obs = _lift_closed(pick, steps=10)
    assert obs[rk.GRIP_VELOCITY][0] == -2.0
    np.testing.assert_allclose(obs[rk.GRIP_STATE][0], R.GRIP_STATE_CLOSED, rtol=1e-3)
    obs, *_ = pick.step(np.array([0.5, 0.0, 0.0, 0.0]))
    assert obs[rk.GRIP_VELOCITY][0] == 0.5
    obs, *_ = pick.step(np.array([0.0, 0.0, 0.0, 0.0]))  # 0 keeps opening (Mime replays the closing)
    assert obs[rk.GRIP_STATE][0] < R.GRIP_STATE_CLOSED - 0.05
    for _ in range(10):
        obs, *_ = pick.step(np.array([2.0, 0.0, 0.0, 0.0]))
    assert obs[rk.GRIP_VELOCITY][0] == 2.0 and obs[rk.GRIP_STATE][0] < 1e-3


def _grasp_cube(env):
    """Put the open gripper around the cube and close it; returns the last info."""
    cube = env.cube_position
    info = {}
    for target in (cube + (0, 0, 0.1), cube + (0, 0, 0.01)):
        for _ in range(200):
            offset = target - env.tool_target
            if np.linalg.norm(offset) < 1e-6:
                break
            speed = min(env.max_linear_velocity, np.linalg.norm(offset) / 0.1)
            env.step(np.array([0.0, *(offset / np.linalg.norm(offset) * speed)]))
    for _ in range(20):
        *_, info = env.step(np.array([-2.0, 0.0, 0.0, 0.0]))
        if info[rk.INFO_GRASPED]:
            break
    return info


def test_grasp_attaches_and_opening_releases(pick):
    pick.reset(seed=3)
    info = _grasp_cube(pick)
    assert info[rk.INFO_GRASPED] and pick.gripper.attached == pick.cube
    for _ in range(15):
        *_, info = pick.step(np.array([0.0, 0.0, 0.0, 0.075]))
    assert info[rk.INFO_GRASPED] and pick.cube_position[2] > 0.08 and info[rk.INFO_SUCCESS]
    *_, info = pick.step(np.array([2.0, 0.0, 0.0, 0.0]))
    assert not info[rk.INFO_GRASPED] and pick.gripper.attached is None
    for _ in range(10):
        pick.step(np.array([0.0, 0.0, 0.0, 0.0]))
    assert pick.cube_position[2] == pytest.approx(pick.cube_size / 2, abs=3e-3)


def test_closing_on_nothing_does_not_grasp(pick):
    pick.reset(seed=0)
    _lift_closed(pick)
    assert pick.gripper.state == R.GripState.CLOSED and not pick.grasped


# ----------------------------------------------------------------------------------------------------
# Rewards and success.


def test_sparse_reward_is_one_on_success_and_ends_the_episode(pick):
    pick.reset(seed=3)
    _grasp_cube(pick)
    rewards = []
    for _ in range(30):
        _, reward, terminated, _, info = pick.step(np.array([0.0, 0.0, 0.0, 0.075]))
        rewards.append(reward)
        if terminated:
            break
    assert terminated and info[rk.INFO_SUCCESS] and rewards[-1] == 1.0 and set(rewards[:-1]) == {0.0}


def test_without_end_on_success_the_episode_goes_on():
    env = PickEnv(image_size=None, end_on_success=False)
    env.reset(seed=3)
    _grasp_cube(env)
    successes = []
    for _ in range(25):
        _, reward, terminated, _, info = env.step(np.array([0.0, 0.0, 0.0, 0.075]))
        assert not terminated and reward == float(info[rk.INFO_SUCCESS])
        successes.append(info[rk.INFO_SUCCESS])
    assert successes[-1] and successes.count(True) > 1
    env.close()


def test_dense_reward_increases_as_the_gripper_approaches_the_cube():
    env = PickEnv(image_size=None, reward="dense")
    env.reset(seed=1)
    rewards = []
    for _ in range(20):
        offset = env.cube_position + (0, 0, 0.05) - env.tool_position
        _, reward, *_ = env.step(np.array([0.0, *(0.075 * offset / np.linalg.norm(offset))]))
        rewards.append(reward)
        expected = -np.linalg.norm(env.cube_position - env.tool_position)
        assert reward == pytest.approx(expected, abs=1e-6)
    assert np.all(np.diff(rewards) > 0)
    env.close()


def test_dense_reward_multiplier_scales_the_shaped_term():
    one = PickEnv(image_size=None, reward="dense")
    two = PickEnv(image_size=None, reward="dense", dense_reward_multiplier=2.0)
    one.reset(seed=0)
    two.reset(seed=0)
    action = np.array([0.0, 0.01, 0.0, 0.0])
    assert two.step(action)[1] == pytest.approx(2 * one.step(action)[1])
    one.close()
    two.close()


def test_pick_type_2_shaping_branches():
    cube, far_tool = np.array([0.5, 0.0, 0.03]), np.array([0.5, 0.2, 0.1])
    near_tool = cube + (0.0, 0.0, 0.01)
    assert pick_dense_reward(cube, far_tool, 0.0, False, 0.02, 2) == pytest.approx(
        -np.linalg.norm(cube - far_tool)
    )
    # Near the cube, an open gripper costs (1 - g); a closed one does not.
    assert pick_dense_reward(cube, near_tool, 0.0, False, 0.02, 2) == pytest.approx(-0.01 - 1.0)
    closed = R.GRIP_STATE_CLOSED
    assert pick_dense_reward(cube, near_tool, closed, False, 0.02, 2) == pytest.approx(-0.01)
    # Grasped: height above the table is rewarded; type 1 ignores it.
    lifted_tool, lifted_cube = np.array([0.5, 0.0, 0.2]), np.array([0.5, 0.0, 0.19])
    grasped = pick_dense_reward(lifted_cube, lifted_tool, 0.5, True, 0.02, 2)
    assert grasped == pytest.approx(-0.01 - (1 - 0.5 / closed) + 0.18)
    assert pick_dense_reward(lifted_cube, lifted_tool, 0.5, True, 0.02, 1) == pytest.approx(-0.01)


def test_bowl_and_push_dense_rewards():
    cube, tool, bowl = np.array([0.5, 0.0, 0.03]), np.array([0.5, 0.0, 0.13]), np.array([0.5, 0.3, 0.03])
    assert bowl_dense_reward(cube, tool, bowl, 0.0, False, 0.03, 1) == pytest.approx(-0.1 - 0.3)
    grasped = bowl_dense_reward(cube + (0, 0, 0.09), tool, bowl, R.GRIP_STATE_CLOSED, True, 0.03, 2)
    assert grasped == pytest.approx(-0.01 + 0.1 - np.linalg.norm(cube + (0, 0, 0.09) - bowl))
    assert push_dense_reward(cube, tool, bowl) == pytest.approx(-0.1 - 0.3)


def test_push_success_is_the_cube_centre_inside_the_fixed_goal_box():
    env = PushEnv(image_size=None)
    env.reset(seed=0)
    goal = env.goal_position
    assert not env.is_success()
    p.resetBasePositionAndOrientation(
        env.cube, (*goal[:2], env.cube_size / 2), (0, 0, 0, 1), physicsClientId=env.client
    )
    assert env.is_success()
    outside = (goal[0], env.goal_workspace[1, 1] + 0.01, env.cube_size / 2)
    p.resetBasePositionAndOrientation(env.cube, outside, (0, 0, 0, 1), physicsClientId=env.client)
    assert not env.is_success()
    env.reset(seed=1)
    np.testing.assert_array_equal(env.goal_position, goal)  # the goal is fixed
    env.close()


# ----------------------------------------------------------------------------------------------------
# Cameras.


def test_depth_conversion_follows_the_spec():
    near, far = 0.5, 2.0
    metric = np.array([[0.5001, 1.0], [1.25, 2.0]])
    z_buffer = (far - far * near / metric) / (far - near)
    depth = depth_to_uint8(z_buffer, near, far)
    assert depth.dtype == np.uint8
    np.testing.assert_array_equal(depth, [[0, 85], [127, 255]])
    assert depth_to_uint8(np.zeros((1, 1)), near, far)[0, 0] == 255  # at the near plane: set to far


def test_default_camera_sees_the_workspace():
    env = BowlEnv(image_size=64, rgb=True)
    obs, _ = env.reset(seed=3)
    background = obs[rk.DEPTH].copy()
    # Lift the bowl out of view: the depth changes where it was, inside the frame.
    p.resetBasePositionAndOrientation(env.bowl, (0, 0, -1), (0, 0, 0, 1), physicsClientId=env.client)
    changed = np.argwhere(env.get_obs()[rk.DEPTH] != background)
    assert len(changed) > 20
    assert changed.min() > 2 and changed.max() < 61
    env.close()


def test_render_views_and_viewpoints():
    env = PickEnv(image_size=32, rgb=True, render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    assert env.unwrapped.default_viewpoint == DEFAULT_VIEWPOINT
    views = env.sample_viewpoints(np.random.default_rng(0), 3)
    assert len(views) == 3 and len(set(views)) == 3
    for view in views:
        assert abs(view.yaw - 90) <= 20 and abs(view.pitch + 28) <= 6 and abs(view.distance - 1.62) <= 0.05
        assert np.all(np.abs(view.target) <= 0.05)
    depth = env.render_views([DEFAULT_VIEWPOINT, *views])
    rgb = env.render_views(views, key=rk.RGB)
    assert depth.shape == (4, 32, 32) and depth.dtype == np.uint8
    assert rgb.shape == (3, 32, 32, 3) and rgb.dtype == np.uint8
    np.testing.assert_array_equal(depth[0], obs[rk.DEPTH])
    assert not np.array_equal(depth[1], depth[0])
    assert env.render().shape == (32, 32, 3)
    with pytest.raises(ValueError, match="key"):
        env.render_views(views, key=rk.GRIP_STATE)
    env.close()


def test_random_viewpoint_is_drawn_from_the_reset_seed():
    env = PickEnv(image_size=32, random_viewpoint=True)
    plain = PickEnv(image_size=32)
    env.reset(seed=11)
    first = env.viewpoint
    env.reset(seed=12)
    assert env.viewpoint != first
    obs, _ = env.reset(seed=11)
    assert env.viewpoint == first != DEFAULT_VIEWPOINT
    plain_obs, _ = plain.reset(seed=11)
    np.testing.assert_array_equal(obs[rk.TOOL_POSITION], plain_obs[rk.TOOL_POSITION])  # same scene
    assert not np.array_equal(obs[rk.DEPTH], plain_obs[rk.DEPTH])
    env.close()
    plain.close()


def test_viewpoint_validation():
    with pytest.raises(ConfigError, match="near"):
        Viewpoint(near=2.0, far=1.0)
    with pytest.raises(ConfigError, match="distance"):
        Viewpoint(distance=0.0)
    with pytest.raises(ValueError, match="non-negative"):
        sample_viewpoints(np.random.default_rng(0), -1)


# ----------------------------------------------------------------------------------------------------
# Simulator state.


def test_sim_state_round_trip_reproduces_observations():
    env = PickEnv(image_size=32, rgb=True, end_on_success=False)
    obs, _ = env.reset(seed=3)
    recorded = [(env.get_sim_state(), obs)]
    cube = env.cube_position
    plan = [np.array([0.0, 0.0, 0.0, -0.05])] * 3 + [np.array([-2.0, 0.02, 0.0, 0.0])] * 3
    plan += [np.array([2.0, 0.0, 0.0, 0.0])]
    for action in plan:
        obs, *_ = env.step(action)
        recorded.append((env.get_sim_state(), obs))
    _grasp_cube(env)
    for _ in range(3):
        obs, *_ = env.step(np.array([0.0, 0.0, 0.0, 0.075]))
        recorded.append((env.get_sim_state(), obs))
    assert env.grasped and env.cube_position[2] > cube[2]

    replay = PickEnv(image_size=32, rgb=True)
    replay.reset(seed=3)
    for state, expected in reversed(recorded):
        assert state.dtype == np.float64 and state.ndim == 1
        replay.set_sim_state(state)
        got = replay.get_obs()
        for key in expected:
            np.testing.assert_array_equal(got[key], expected[key], err_msg=key)
    assert not replay.grasped
    replay.set_sim_state(recorded[-1][0])
    assert replay.grasped and replay.gripper.attached == replay.cube
    with pytest.raises(ValueError, match="sim state"):
        replay.set_sim_state(recorded[0][0][:-1])
    env.close()
    replay.close()


@pytest.mark.parametrize("task", ["pick", "bowl", "push"])
def test_the_expert_goes_through_the_tasks_stages_in_order(task):
    env = make_env(task, image_size=None)
    try:
        seen: list[str] = []
        run_episode(env, make_expert(task), seed=0, on_step=lambda *step: seen.append(step[-1]["stage"]))
        assert list(dict.fromkeys(seen)) == list(stage_names(task))  # every stage, in order, none skipped
        state = env.unwrapped.get_sim_state()
        _, info = env.reset(seed=0)
        assert info["stage"] == stage_names(task)[0]
        env.unwrapped.set_sim_state(state)  # a restored success counts from there
        assert env.step(np.zeros(4, np.float32))[-1]["stage"] == "success"
    finally:
        env.close()
