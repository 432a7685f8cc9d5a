"""Demo collection: successful episodes only, multi-view frames, reproducibility across workers, append."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rrlfd import keys as rk
from rrlfd.data import open_dataset
from rrlfd.data.collect import (
    SCRIPTED_EXPERT,
    CollectConfig,
    CollectionError,
    collect_demos,
)
from rrlfd.data.recorder import viewpoints_from_attr
from rrlfd.envs import make_env
from rrlfd.errors import ConfigError, DataError

S = 24
# With a 100-step horizon the Pick script (95-126 steps) is cut short on some seeds: seeds 0 and 2 still lift
# the cube in time, seed 1 does not. Measured on PyBullet 3.2.7 (the UR5 episodes are pure functions of the
# seed); a regression test: the seed numbers and counts below follow from it, not from a specification.
HORIZON = 100
PICK = CollectConfig(
    task="pick", episodes=2, out=Path("unused.h5"), image_size=S, viewpoints=3, max_episode_steps=HORIZON
)


def read_all(path: Path) -> tuple[dict, list]:
    with open_dataset(path) as reader:
        return reader.info, reader.load_all()


def test_collect_keeps_successes_records_views_and_is_reproducible(tmp_path: Path) -> None:
    out = tmp_path / "pick.h5"
    summary = collect_demos(replace(PICK, out=out), progress=False)
    assert (summary.episodes, summary.skipped, summary.attempts) == (2, 1, 3)  # measured (see HORIZON)
    assert (summary.first_seed, summary.last_seed, summary.num_views, summary.image_size) == (0, 2, 3, S)
    assert summary.success_rate == pytest.approx(2 / 3)
    line = summary.to_dict()
    assert {"episodes", "steps", "skipped", "seconds", "file", "success_rate"} <= set(line)
    json.dumps(line)

    info, episodes = read_all(out)
    assert (info.task, info.image_key, info.num_views, info.image_size) == ("pick", rk.DEPTH, 3, S)
    assert info.expert == SCRIPTED_EXPERT
    # no recording-only settings such as end_on_success
    assert info.env_config == {"image_size": S, "camera": "mime"}
    assert json.loads(info.camera)["yaw"] == 90.0
    assert [e.seed for e in episodes] == [0, 2]
    assert summary.steps == sum(e.length for e in episodes)

    env = make_env("pick", image_size=S, end_on_success=False)
    raw = env.unwrapped
    for episode in episodes:
        assert episode.success and episode.attrs["success_any"] and episode.attrs["horizon"] == HORIZON
        assert episode.obs[rk.DEPTH].shape == (episode.length, 3, S, S)
        views = viewpoints_from_attr(episode.attrs["viewpoints"])
        assert views[0] == raw.default_viewpoint and len(set(views)) == 3
        # View 0 is the observation's frame; the other views are rendered from their own cameras.
        obs, _ = env.reset(seed=episode.seed)
        np.testing.assert_array_equal(episode.obs[rk.DEPTH][0, 0], obs[rk.DEPTH])
        np.testing.assert_array_equal(episode.obs[rk.DEPTH][0, 1:], raw.render_views(views[1:]))
        assert not np.array_equal(episode.obs[rk.DEPTH][0, 1], episode.obs[rk.DEPTH][0, 0])
        # Each step's sim state is the state of its observation (before its action).
        t = episode.length // 2
        raw.set_sim_state(episode.sim_states[t])
        np.testing.assert_array_equal(raw.get_obs()[rk.TOOL_POSITION], episode.obs[rk.TOOL_POSITION][t])
        np.testing.assert_array_equal(raw.render_views(views)[2], episode.obs[rk.DEPTH][t, 2])
        assert episode.rewards[-1] == 1.0  # sparse reward: solved at the last step
    env.close()

    # Two worker processes keep the same episodes, step for step.
    parallel = tmp_path / "pick2.h5"
    summary2 = collect_demos(replace(PICK, out=parallel, workers=2), progress=False)
    assert (summary2.episodes, summary2.skipped, summary2.last_seed) == (2, 1, 2)
    _, episodes2 = read_all(parallel)
    for one, two in zip(episodes, episodes2, strict=True):
        assert one.seed == two.seed and one.attrs == two.attrs
        for key in one.obs:
            np.testing.assert_array_equal(one.obs[key], two.obs[key])
        np.testing.assert_array_equal(one.actions, two.actions)
        np.testing.assert_array_equal(one.sim_states, two.sim_states)


def test_append_continues_the_seeds_and_checks_the_dataset(tmp_path: Path) -> None:
    out = tmp_path / "pick.h5"
    first = replace(PICK, out=out, episodes=1, viewpoints=1, camera="workspace")
    collect_demos(first, progress=False)
    with pytest.raises(DataError, match="already exists; pass `--append`"):
        collect_demos(first, progress=False)
    _, before = read_all(out)

    # Without size, views or camera, appending takes the dataset's.
    more = replace(first, append=True, image_size=None, viewpoints=None, camera=None)
    summary = collect_demos(more, progress=False)
    assert (summary.first_seed, summary.skipped, summary.last_seed, summary.total_episodes) == (1, 1, 2, 2)
    info, after = read_all(out)
    assert [e.seed for e in after] == [0, 2] and info.num_views == 1 and info.image_size == S
    assert info.env_config == {"image_size": S, "camera": "workspace"}
    np.testing.assert_array_equal(after[0].obs[rk.DEPTH], before[0].obs[rk.DEPTH])  # untouched

    with pytest.raises(ConfigError, match="already holds seeds up to 2"):
        collect_demos(replace(first, append=True, seed=1), progress=False)
    with pytest.raises(DataError, match="cannot append"):
        collect_demos(replace(first, append=True, image_size=S + 8), progress=False)
    with pytest.raises(DataError, match="cannot append"):
        collect_demos(replace(first, append=True, viewpoints=2), progress=False)
    with pytest.raises(DataError, match="match its image size and camera"):
        collect_demos(replace(first, append=True, camera="mime"), progress=False)
    assert read_all(out)[1][1].seed == 2 and len(read_all(out)[1]) == 2


def test_collection_gives_up_after_the_cap(tmp_path: Path) -> None:
    out = tmp_path / "never.h5"
    hopeless = replace(PICK, out=out, episodes=1, viewpoints=1, max_episode_steps=20, max_attempts=2)
    with pytest.raises(
        CollectionError, match=r"only 0 of 1 pick episodes succeeded in 2 attempts \(seeds 0-1\)"
    ):
        collect_demos(hopeless, progress=False)
    assert not out.exists()  # nothing kept: no empty file left behind


def test_adroit_collection_with_a_dapg_expert(tmp_path: Path, shared_adroit: Path) -> None:
    """Pen runs to its 100-step time limit; the DAPG expert fails seed 1 (measured), which is skipped."""
    out = tmp_path / "pen.h5"
    expert = shared_adroit / "pen-v0.pickle"
    summary = collect_demos(
        CollectConfig(task="pen", episodes=2, out=out, image_size=S, expert=expert), progress=False
    )
    assert (summary.episodes, summary.skipped, summary.steps, summary.num_views) == (2, 1, 200, 1)
    info, episodes = read_all(out)
    assert info.expert == str(expert.resolve()) and info.env_config == {"image_size": S, "camera": "fixed"}
    assert [e.seed for e in episodes] == [0, 2]
    for episode in episodes:
        assert episode.obs[rk.RGB].shape == (100, 1, S, S, 3) and episode.success
        assert episode.attrs["viewpoints"] == [{"camera": "fixed"}]
        assert episode.rewards[-1] == 1.0  # the sparse reward pays while DAPG success holds


def test_config_errors() -> None:
    out = Path("x.h5")
    with pytest.raises(ConfigError, match="records one camera view per step; got `--viewpoints 5`"):
        CollectConfig(task="door", episodes=1, out=out, viewpoints=5, expert=Path("door.pickle"))
    with pytest.raises(ConfigError, match="needs a state-based expert policy; pass `--expert PATH`"):
        CollectConfig(task="door", episodes=1, out=out)
    with pytest.raises(ConfigError, match="uses its scripted expert; drop `--expert"):
        CollectConfig(task="pick", episodes=1, out=out, expert=Path("a.pickle"))
    with pytest.raises(ConfigError, match="`episodes` must be a positive integer; got 0"):
        CollectConfig(task="pick", episodes=0, out=out)
    with pytest.raises(ConfigError, match="`max_attempts` \\(1\\) must be at least `episodes` \\(2\\)"):
        CollectConfig(task="pick", episodes=2, out=out, max_attempts=1)
    with pytest.raises(ConfigError, match="unknown task 'lift'"):
        CollectConfig(task="lift", episodes=1, out=out)


def test_resume_completes_an_interrupted_collection_to_the_uninterrupted_dataset(tmp_path: Path) -> None:
    whole, cut = tmp_path / "whole.h5", tmp_path / "cut.h5"
    collect_demos(replace(PICK, out=whole, episodes=3, viewpoints=1), progress=False)
    # An interrupted collection is what it kept: here its first episode.
    collect_demos(replace(PICK, out=cut, episodes=1, viewpoints=1), progress=False)
    summary = collect_demos(replace(PICK, out=cut, episodes=3, viewpoints=1, resume=True), progress=False)
    assert (summary.episodes, summary.total_episodes, summary.first_seed) == (2, 3, 1)
    (_, expected), (_, resumed) = read_all(whole), read_all(cut)
    assert len(resumed) == 3
    for a, b in zip(expected, resumed, strict=True):
        assert a.seed == b.seed
        np.testing.assert_array_equal(a.actions, b.actions)
    again = collect_demos(replace(PICK, out=cut, episodes=3, viewpoints=1, resume=True), progress=False)
    assert (again.episodes, again.total_episodes) == (0, 3)
    # Nothing kept yet: the collection starts at its own first seed.
    fresh = replace(PICK, out=tmp_path / "new.h5", episodes=1, viewpoints=1, seed=2, resume=True)
    empty = collect_demos(fresh, progress=False)
    assert (empty.first_seed, empty.episodes) == (2, 1)
