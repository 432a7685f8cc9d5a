"""The Adroit tasks: API, observation layout, seeding, success rule, rewards, sim state, rendering."""

import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from rrlfd import keys as rk
from rrlfd.envs import get_task, make_env
from rrlfd.envs.adroit import (
    FULL_STATE_DIMS,
    AdroitEnvConfig,
    DapgSuccessCounter,
    DoorEnv,
    RenderBackendError,
)
from rrlfd.envs.adroit.rendering import backend_error_message, select_gl_backend
from rrlfd.errors import ConfigError, DataError

TASKS = ("door", "hammer", "pen", "relocate")
ROBOT_DIMS = {"door": 100, "hammer": 98, "pen": 72, "relocate": 54}  # docs/original.md §3.3
SIZE = 64


def _random_steps(env, num_steps, seed=0):
    rng = np.random.default_rng(seed)
    obs = None
    for _ in range(num_steps):
        obs, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
    return obs


def _assert_obs_equal(a, b):
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


@pytest.mark.filterwarnings("ignore:.*A Box observation space m")  # joint states are unbounded
@pytest.mark.parametrize("task", TASKS)
def test_check_env(task):
    env = make_env(task, image_size=SIZE, render_mode="rgb_array")
    check_env(env.unwrapped)


@pytest.mark.parametrize("task", TASKS)
def test_observation_layout(task):
    spec = get_task(task)
    env = make_env(task, image_size=SIZE)
    obs, info = env.reset(seed=0)
    assert list(obs) == [rk.RGB, *spec.proprio_keys, rk.FULL_STATE]
    assert obs[rk.RGB].dtype == np.uint8 and obs[rk.RGB].shape == (SIZE, SIZE, 3)
    for key in (*spec.proprio_keys, rk.FULL_STATE):
        assert obs[key].dtype == np.float32 and obs[key].ndim == 1, key
    assert sum(obs[key].size for key in spec.proprio_keys) == ROBOT_DIMS[task]
    assert obs[rk.PALM_POS].shape == (3,)
    assert obs[rk.FULL_STATE].shape == (FULL_STATE_DIMS[task],)
    assert env.action_space.shape == (spec.action_dim,)
    assert info == {rk.INFO_SUCCESS: False, rk.INFO_SUCCESS_ANY: False, rk.INFO_GOAL_ACHIEVED: False}
    obs = _random_steps(env, 10)
    assert env.observation_space.contains(obs)
    env.close()


def test_observation_values_follow_the_spec():
    door = make_env("door", image_size=None)
    door.reset(seed=0)
    obs = _random_steps(door, 5)
    sim = door.unwrapped.data
    np.testing.assert_array_equal(obs[rk.QPOS], sim.qpos[:-2].astype(np.float32))
    np.testing.assert_array_equal(obs[rk.TACTILE], np.clip(sim.sensordata[:41], -5, 5).astype(np.float32))
    np.testing.assert_array_equal(obs[rk.FULL_STATE], door.unwrapped._sim._get_obs().astype(np.float32))
    hammer = make_env("hammer", image_size=None)
    hammer.reset(seed=0)
    obs = _random_steps(hammer, 20)
    qvel = hammer.unwrapped.data.qvel
    assert np.abs(qvel).max() > 1  # the clip below is exercised
    np.testing.assert_array_equal(obs[rk.QVEL], np.clip(qvel[:-6], -1, 1).astype(np.float32))
    relocate = make_env("relocate", image_size=None)
    obs, _ = relocate.reset(seed=0)
    assert rk.QVEL not in obs and rk.RGB not in obs
    np.testing.assert_array_equal(
        obs[rk.TACTILE], relocate.unwrapped.data.sensordata[20:41].astype(np.float32)
    )


@pytest.mark.parametrize("task", TASKS)
def test_reset_is_a_pure_function_of_the_seed(task):
    env = make_env(task, image_size=None)
    first, _ = env.reset(seed=7)
    state_seed_7 = env.unwrapped.get_sim_state()
    _random_steps(env, 5)
    other, _ = env.reset(seed=8)
    assert not np.array_equal(other[rk.FULL_STATE], first[rk.FULL_STATE])  # the scene is randomized
    _random_steps(env, 5)
    moved = env.unwrapped.get_sim_state()
    moved[:3] += 0.05  # a scene row outside v1's randomized coordinates (e.g. the ball's height)
    env.unwrapped.set_sim_state(moved)
    again, _ = env.reset(seed=7)
    _assert_obs_equal(first, again)
    np.testing.assert_array_equal(env.unwrapped.get_sim_state(), state_seed_7)
    fresh = make_env(task, image_size=None)
    _assert_obs_equal(first, fresh.reset(seed=7)[0])


@pytest.mark.parametrize("task", TASKS)
def test_episode_horizon(task):
    env = make_env(task, image_size=None)
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    num_steps, truncated = 0, False
    while not truncated:
        _, _, terminated, truncated, _ = env.step(zero)
        assert not terminated
        num_steps += 1
    assert num_steps == get_task(task).max_episode_steps == (100 if task == "pen" else 200)


def test_dapg_success_counter_on_a_hand_made_goal_sequence():
    counter = DapgSuccessCounter(threshold=3)
    goals = [False, True, False, True, True, False, True, False, True]
    success = [counter.update(g) for g in goals]
    assert success == [False] * 6 + [True] * 3  # the 4th goal step (index 6) passes "more than 3"
    assert counter.num_goal_steps == 5 and counter.success_any
    counter.reset()
    assert not counter.success and not counter.success_any and counter.num_goal_steps == 0
    counter.update(True)
    assert counter.success_any and not counter.success


def _open_door_state(env):
    """The current state with the door hinge at 1.5 rad (the goal is >= 1.35)."""
    hinge = env.unwrapped._sim.door_hinge_addrs
    env.unwrapped.data.qpos[hinge] = 1.5
    mujoco.mj_forward(env.unwrapped.model, env.unwrapped.data)
    return env.unwrapped.get_sim_state()


@pytest.mark.parametrize("end_on_success", [False, True])
def test_sparse_reward_and_end_on_success(end_on_success):
    env = make_env("door", image_size=None, end_on_success=end_on_success)
    env.reset(seed=0)
    open_state = _open_door_state(env)
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    rewards, terminations = [], []
    for _ in range(30):
        env.unwrapped.set_sim_state(open_state)  # hold the door open: the goal is achieved on every step
        _, reward, terminated, _, info = env.step(zero)
        assert info[rk.INFO_GOAL_ACHIEVED] and info[rk.INFO_SUCCESS_ANY]
        assert info[rk.INFO_SUCCESS] == (len(rewards) >= 25)
        rewards.append(reward)
        terminations.append(terminated)
        if terminated:
            break
    if end_on_success:
        assert rewards == [0.0] * 25 + [1.0] and terminations[-1]
    else:
        assert rewards == [0.0] * 25 + [1.0] * 5 and not any(terminations)
    env.reset(seed=0)
    assert not env.step(zero)[4][rk.INFO_SUCCESS_ANY]  # a new episode starts counting afresh


@pytest.mark.parametrize(("task", "body"), [("door", "frame"), ("relocate", "Object")])
def test_dense_reward_penalizes_the_palm_distance(task, body):
    """DAPG's shaped reward falls by 0.1 per metre from the palm to the handle / ball (v1 flips the sign)."""
    env = make_env(task, image_size=None, reward="dense", dense_reward_multiplier=2.0)
    env.reset(seed=0)
    unwrapped = env.unwrapped
    model, data = unwrapped.model, unwrapped.data
    target = unwrapped._sim.handle_site_id if task == "door" else None
    palm = data.site_xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "S_grasp")].copy()

    def distance():
        other = data.site_xpos[target] if target is not None else data.xpos[unwrapped._sim.obj_body_id]
        return np.linalg.norm(palm - other)

    near, d_near = unwrapped._shaped_reward(), distance()
    model.body(body).pos[0] += 0.3
    mujoco.mj_forward(model, data)
    far, d_far = unwrapped._shaped_reward(), distance()
    assert d_far > d_near
    np.testing.assert_allclose(near - far, 0.1 * (d_far - d_near), rtol=1e-9)
    # The step reward is multiplier * shaped reward + DAPG success.
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    _, reward, _, _, info = env.step(zero)
    assert reward == pytest.approx(2.0 * unwrapped._shaped_reward() + float(info[rk.INFO_SUCCESS]))


@pytest.mark.parametrize("task", TASKS)
def test_sim_state_round_trip_reproduces_the_observation(task):
    env = make_env(task, image_size=SIZE)
    env.reset(seed=3)
    obs = _random_steps(env, 8)
    state = env.unwrapped.get_sim_state()
    assert state.dtype == np.float64 and state.shape == (env.unwrapped.sim_state_size,)
    later = _random_steps(env, 8, seed=1)
    assert not np.array_equal(later[rk.QPOS], obs[rk.QPOS])
    env.unwrapped.set_sim_state(state)
    _assert_obs_equal(obs, env.unwrapped.get_obs())
    # A fresh env, never reset, restores the same observation and continues identically.
    fresh = make_env(task, image_size=SIZE)
    fresh.unwrapped.set_sim_state(state)
    _assert_obs_equal(obs, fresh.unwrapped.get_obs())
    action = np.full(env.action_space.shape, 0.3, dtype=np.float32)
    _assert_obs_equal(env.unwrapped.step(action)[0], fresh.unwrapped.step(action)[0])
    with pytest.raises(DataError, match="sim state must be a vector of"):
        env.unwrapped.set_sim_state(state[:-1])
    env.close()
    fresh.close()


@pytest.mark.parametrize("task", TASKS)
def test_reset_from_initial_state_dict(task):
    """v1's own get_env_state() restores (Hammer and Relocate add keys that v1's set_env_state rejects)."""
    source = make_env(task, image_size=None)
    expected, _ = source.reset(seed=5)
    state_dict = source.unwrapped._sim.get_env_state()
    env = make_env(task, image_size=None)
    obs, info = env.reset(seed=11, options={"initial_state_dict": state_dict})
    _assert_obs_equal(expected, obs)
    assert not info[rk.INFO_SUCCESS]
    del state_dict["qvel"]
    with pytest.raises(DataError, match="lacks qvel"):
        env.reset(options={"initial_state_dict": state_dict})


def test_reset_from_a_hand_dapg_demo_state(shared_adroit):
    from rrlfd.experts.dapg import RestrictedUnpickler

    with (shared_adroit / "door-v0_demos.pickle").open("rb") as file:
        demos = RestrictedUnpickler(file).load()  # lists of dicts of numpy arrays
    init = demos[0]["init_state_dict"]
    env = make_env("door", image_size=None)
    env.reset(options={"initial_state_dict": init})
    np.testing.assert_allclose(env.unwrapped.data.qpos, init["qpos"])
    np.testing.assert_allclose(env.unwrapped.model.body("frame").pos, init["door_body_pos"])


def test_rendering():
    env = make_env("pen", image_size=SIZE, render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    frame = obs[rk.RGB]
    assert frame.std() > 10 and len(np.unique(frame.reshape(-1, 3), axis=0)) > 50
    np.testing.assert_array_equal(env.render(), frame)  # render() at the observation size reuses the frame
    env.close()
    env.close()  # closing twice is harmless
    video = make_env("door", image_size=None, render_mode="rgb_array", render_size=48)
    video.reset(seed=0)
    assert video.render().shape == (48, 48, 3)
    fixed = make_env("door", image_size=SIZE, camera="fixed").reset(seed=0)[0][rk.RGB]
    assert not np.array_equal(fixed, make_env("door", image_size=SIZE).reset(seed=0)[0][rk.RGB])


def test_fast_renderer_matches_mujoco_renderer():
    """The shared-context renderer draws exactly what mujoco.Renderer draws with the same settings."""
    env = make_env("hammer", image_size=SIZE)
    obs, _ = env.reset(seed=0)
    model = env.unwrapped.model
    reference = mujoco.Renderer(model, SIZE, SIZE)  # the model already has the fast settings
    reference.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
    reference.update_scene(env.unwrapped.data, camera="vil_camera")
    np.testing.assert_array_equal(obs[rk.RGB], reference.render())
    reference.close()
    env.close()


def test_option_errors():
    with pytest.raises(ConfigError, match="unknown camera 'top'; this model has: fixed, vil_camera"):
        make_env("door", image_size=None, camera="top")
    with pytest.raises(ConfigError, match="`image_size` must be a positive number of pixels or None; got 0"):
        AdroitEnvConfig(image_size=0)
    with pytest.raises(ConfigError, match="`reward` must be 'sparse' or 'dense'"):
        AdroitEnvConfig(reward="shaped")
    with pytest.raises(ConfigError, match="`render_mode` must be None or 'rgb_array'"):
        DoorEnv(image_size=None, render_mode="human")


def test_gl_backend_selection():
    def only(*present):
        return lambda name: f"lib{name}.so" if name in present else None

    assert select_gl_backend({}, only("EGL", "OSMesa")) == "egl"
    assert select_gl_backend({}, only("OSMesa")) == "osmesa"
    assert select_gl_backend({}, only()) is None
    assert select_gl_backend({"MUJOCO_GL": "glfw"}, only("EGL")) == "glfw"  # the user's choice wins
    message = backend_error_message(None, "FatalError: no context")
    assert "libegl1" in message and "libosmesa6" in message and "MUJOCO_GL" in message and "\n" not in message
    assert "MUJOCO_GL='osmesa'" in backend_error_message("osmesa", "AttributeError: x")
    assert "imported before rrlfd.envs.adroit" in backend_error_message(None, "x", mujoco_imported_first=True)


def _run_python(code, **environ):
    # A fresh process, as a user starts it (this one has MUJOCO_GL and mujoco's PYOPENGL_PLATFORM set).
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")} | environ
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)


def test_backend_is_chosen_at_import_and_respects_the_user():
    code = "import os, rrlfd.envs.adroit as a; print(os.environ.get('MUJOCO_GL'), a.GL_BACKEND)"
    expected = select_gl_backend({})
    assert _run_python(code).stdout.split() == [str(expected), str(expected)]
    assert _run_python(code, MUJOCO_GL="egl").stdout.split() == ["egl", "egl"]


def test_a_script_that_never_closes_its_env_exits_quietly():
    # mujoco.egl terminates its display at exit; the renderers must be freed before that, not after.
    code = (
        "from rrlfd.envs.registry import make_env\nenv = make_env('door', image_size=16)\nenv.reset(seed=0)\n"
    )
    result = _run_python(code, MUJOCO_GL="egl")
    assert result.returncode == 0, result.stderr
    assert "Exception ignored" not in result.stderr and "Traceback" not in result.stderr, result.stderr


def test_unusable_backend_gives_a_one_line_error():
    import ctypes.util

    if ctypes.util.find_library("OSMesa") is not None:
        pytest.skip("OSMesa is installed here, so MUJOCO_GL=osmesa works")
    code = (
        "import sys\n"
        "try:\n    import rrlfd.envs.adroit\n"
        "except Exception as err:\n    print(type(err).__name__); print(err)\n"
    )
    result = _run_python(code, MUJOCO_GL="osmesa")
    name, message = result.stdout.strip().split("\n")
    assert name == RenderBackendError.__name__
    assert "MUJOCO_GL='osmesa'" in message and "libosmesa6" in message
