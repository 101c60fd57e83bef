"""What the distribution ships: every package, and the scenarios and Zenoh configurations found by name."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from fleet import resources
from fleet.session import LEASE_MS, file_config

ROOT = Path(__file__).resolve().parents[2]


def test_every_package_of_the_sources_is_in_the_distribution():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for top in ("fleet", "vehicles", "bridge")
             for p in (ROOT / top).rglob("*.py")}  # a folder of modules is a package, __init__.py or not
    assert found <= listed and {p for p in listed - found if not p.startswith("fleet.deploy")} == set()


def test_the_shipped_files_are_the_clones_deploy_folder():
    assert resources.deploy_dir() == ROOT / "deploy"
    assert list(resources.scenarios()) == sorted(p.stem for p in (ROOT / "deploy" / "scenarios").glob("*.toml"))
    assert set(resources.zenoh_configs()) == {"client", "router", "secure-client", "secure-router"}
    assert resources.scenario(resources.DEMO) == ROOT / "deploy" / "scenarios" / "case1.toml"


def test_a_scenario_is_a_file_or_a_shipped_name(tmp_path):
    mine = tmp_path / "mine.toml"
    mine.write_text("")
    assert resources.scenario(mine) == mine
    assert resources.scenario("pool.toml") == resources.scenarios()["pool"]
    with pytest.raises(LookupError, match="case1, "):
        resources.scenario("nosuch")
    with pytest.raises(LookupError):
        resources.scenario("elsewhere/case1")  # a path is a path: not found there, not looked up by name


def test_the_shipped_zenoh_configurations_load_with_the_runtimes_lease():
    for name, path in resources.zenoh_configs().items():
        file_config(path)
        assert f"lease: {LEASE_MS}" in path.read_text(), name
