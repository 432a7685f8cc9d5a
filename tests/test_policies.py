"""rrlfd.policies: a residual run's base is rebuilt from what its checkpoint names, or refused in one line."""

import json

import pytest

from rrlfd.errors import DataError, MissingFileError
from rrlfd.experiments.pipeline import train_residual
from rrlfd.policies import load_run_policy, parse_base, read_run_info


@pytest.fixture(scope="module")
def scripted_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "res"
    train_residual("scripted", "pick", out, preset="tiny", frames=60, eval_every=60, progress=False)
    return out


def _rename_base(run, base_run):
    for meta_path in (run / "checkpoints").glob("*.json"):
        meta = json.loads(meta_path.read_text())
        meta["base_run"] = base_run
        meta_path.write_text(json.dumps(meta))


def test_a_scripted_residual_run_loads_with_its_base(scripted_run):
    assert read_run_info(scripted_run)["kind"] == "residual"
    policy = load_run_policy(scripted_run)
    assert type(policy.base).__name__ == "ScriptedBase"


def test_a_missing_bc_base_and_a_python_built_base_are_refused(scripted_run, tmp_path):
    import shutil

    run = tmp_path / "copy"
    shutil.copytree(scripted_run, run)
    _rename_base(run, str(tmp_path / "gone_bc_run"))
    with pytest.raises(MissingFileError, match="does not exist any more"):
        load_run_policy(run)
    _rename_base(run, None)
    with pytest.raises(DataError, match="built in Python"):
        load_run_policy(run)


def test_a_bc_spec_must_name_a_bc_run(scripted_run):
    from rrlfd.errors import ConfigError

    with pytest.raises(ConfigError, match="is a 'residual' run"):
        parse_base(f"bc:{scripted_run}")
    with pytest.raises(ConfigError, match="is a 'residual' run"):
        parse_base(str(scripted_run))
