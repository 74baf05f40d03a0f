"""The benchmark runner, fast: its folder key (the model named by its content, the controller,
the suite, town, seed and time limit), the model file and the episodes it specifies."""

from __future__ import annotations

import hashlib

import pytest
from runner_fakes import SPECS, _config

from lbw.artifacts import config_dict, config_hash
from lbw.bench.runner import BenchConfig, BenchError
from lbw.code_versions import CODE_VERSIONS
from lbw.control.pid import ControllerConfig

# -- the folder key -----------------------------------------------------------------------------

SALT = f"bench-v{CODE_VERSIONS['episode']}"  # the episode code's version names the folder


def _identity(model: str, **kw) -> dict:
    return {"model": model, "suite": "nc-regular", "town": "Town02", "seed": 0, "max_seconds": None, **kw}


def test_the_bench_key_of_the_expert_names_suite_town_seed_and_time_limit() -> None:
    base = BenchConfig("expert", "nc-regular")
    assert base.key() == config_hash(_identity("expert"), salt=SALT)
    assert BenchConfig("expert", "nc-regular", town="Town02", episodes=7).key() == base.key()
    assert BenchConfig("expert", "nc-regular", town="Town01", seed=3, max_seconds=4).key() == config_hash(
        _identity("expert", town="Town01", seed=3, max_seconds=4.0), salt=SALT
    )
    assert (
        BenchConfig("expert", "nc-regular", max_seconds=4).key()
        == BenchConfig("expert", "nc-regular", max_seconds=4.0).key()
    )  # 4 s is 4.0 s
    assert BenchConfig("expert", "nc-dense").key() == config_hash(
        {**_identity("expert"), "suite": "nc-dense"}, salt=SALT
    )


def test_the_bench_key_of_a_model_names_its_content_and_the_controller(tmp_path, monkeypatch) -> None:
    controller = config_dict(ControllerConfig())
    folder = tmp_path / "model"
    folder.mkdir()
    (folder / "model.pt").write_bytes(b"abc")
    copy = tmp_path / "copy.pt"
    copy.write_bytes(b"abc")
    expected = config_hash(_identity("ba7816bf8f01cfea", controller=controller), salt=SALT)  # sha256("abc")
    assert BenchConfig(str(folder), "nc-regular").key() == expected
    assert BenchConfig(str(folder / "model.pt"), "nc-regular").key() == expected
    assert BenchConfig(str(copy), "nc-regular").key() == expected  # a copied model keeps its results
    copy.write_bytes(b"abd")
    other = hashlib.sha256(b"abd").hexdigest()[:16]
    assert BenchConfig(str(copy), "nc-regular").key() == config_hash(
        _identity(other, controller=controller), salt=SALT
    )
    assert BenchConfig("oracle", "nc-regular").key() == config_hash(
        _identity("oracle", controller=controller), salt=SALT
    )
    tuned = ControllerConfig(lookahead_min=4.0)  # a bench with another controller is another bench
    assert BenchConfig("oracle", "nc-regular", controller=tuned).key() == config_hash(
        _identity("oracle", controller=config_dict(tuned)), salt=SALT
    )
    assert (
        BenchConfig("oracle", "nc-regular", controller=ControllerConfig()).key()
        == BenchConfig("oracle", "nc-regular").key()
    )
    monkeypatch.setitem(
        CODE_VERSIONS, "episode", CODE_VERSIONS["episode"] + 1
    )  # another code: another folder
    assert BenchConfig("expert", "nc-regular").key() == config_hash(
        _identity("expert"), salt=f"bench-v{CODE_VERSIONS['episode']}"
    )


def test_a_missing_model_is_named() -> None:
    with pytest.raises(BenchError) as err:
        BenchConfig("/no/such/model", "nc-regular").key()
    assert str(err.value) == (
        "no model checkpoint at '/no/such/model' (give a model folder, a model.pt, 'expert' or 'oracle')"
    )


def test_the_model_file_of_a_folder_a_file_and_the_references(tmp_path) -> None:
    assert BenchConfig("expert", "nc-empty").model_file() is None
    assert BenchConfig("oracle", "nc-empty").model_file() is None
    (tmp_path / "model.pt").write_bytes(b"x")
    assert BenchConfig(str(tmp_path), "nc-empty").model_file() == tmp_path / "model.pt"
    assert BenchConfig(str(tmp_path / "model.pt"), "nc-empty").model_file() == tmp_path / "model.pt"
    (tmp_path / "empty").mkdir()
    with pytest.raises(BenchError, match="no model checkpoint"):
        BenchConfig(str(tmp_path / "empty"), "nc-empty").model_file()


def test_specs_are_the_suites_first_episodes() -> None:
    assert [s.id for s in _config(3).specs()] == [s.id for s in SPECS[:3]]
    assert len(BenchConfig("expert", "nc-empty").specs()) == 50  # 25 routes x 2 traffic seeds
    assert [s.id for s in BenchConfig("expert", "ob", town="Town02", episodes=1).specs()] == [
        "ob-Town02-r00-s0"
    ]
