"""The package's face: `import rrlfd` registers the tasks cheaply and exports what a Python user needs."""

import subprocess
import sys

import rrlfd


def test_import_rrlfd_registers_the_tasks_without_loading_a_simulator_or_torch():
    code = (
        "import sys, gymnasium as gym, rrlfd\n"
        "assert not {'pybullet', 'mujoco', 'torch'} & set(sys.modules), sorted(sys.modules)\n"
        "env = gym.make('rrlfd/UR5Pick-v0', image_size=None)\n"
        "obs, _ = env.reset(seed=0)\n"
        "assert 'cube_position' in obs and 'pybullet' in sys.modules\n"
        "print(len(rrlfd.TASKS))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "7"


def test_every_exported_name_resolves():
    for name in rrlfd.__all__:
        assert getattr(rrlfd, name) is not None
    assert rrlfd.BasePolicy.__module__ == "rrlfd.base_policy"


def test_an_unknown_name_is_an_attribute_error():
    try:
        rrlfd.not_a_name  # noqa: B018
    except AttributeError as err:
        assert "not_a_name" in str(err)
    else:
        raise AssertionError("expected AttributeError")


def test_the_dataset_commands_start_without_torch():
    # Their `--help` stays instant: the data layer loads its torch modules on first use.
    code = (
        "import sys\n"
        "import rrlfd.commands.collect, rrlfd.commands.ingest_hand_dapg, rrlfd.commands.ingest_minari\n"
        "assert 'torch' not in sys.modules\n"
        "import rrlfd.data as data\n"
        "assert data.BCDataConfig.__module__ == 'rrlfd.data.bc_dataset' and 'torch' in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
