"""The wheel's contents as pyproject.toml declares them: every package, the maps, the checkpoint."""

from __future__ import annotations

import shutil
import tomllib

from sim2d import scene as scene_mod

from conftest import ROOT

SETUPTOOLS = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]


def test_every_package_folder_is_listed():
    # The list is explicit (the maps need a package name of their own), so a new package must be added to it.
    found = {".".join(p.parent.relative_to(ROOT).parts) for top in ("sim2d", "leader", "leader_cli", "viz")
             for p in (ROOT / top).rglob("__init__.py")}
    assert set(SETUPTOOLS["packages"]) == found | {"sim2d.maps"}


def test_the_wheel_carries_every_map_file_and_the_checkpoint():
    assert SETUPTOOLS["package-dir"] == {"sim2d.maps": "maps"}
    data = SETUPTOOLS["package-data"]
    maps = ROOT / "maps"
    shipped = {p.name for pattern in data["sim2d.maps"] for p in maps.glob(pattern)}
    # make_maps.py travels as a module of sim2d.maps.
    assert shipped | {"make_maps.py"} == {p.name for p in maps.iterdir() if p.is_file()}
    for package in ("leader.learning", "leader.rl"):  # LEADER's checkpoint, ESAC's policy
        folder = ROOT.joinpath(*package.split("."))
        assert any(p.suffix == ".pt" for pattern in data[package] for p in folder.glob(pattern))


def test_scene_dir_prefers_the_installed_maps(tmp_path, monkeypatch):
    assert scene_mod.scene_dir() == ROOT / "maps"  # a checkout: no sim2d/maps folder
    installed = tmp_path / "sim2d" / "maps"
    installed.mkdir(parents=True)
    for name in ("straight.toml", "straight.net.xml"):
        shutil.copy(ROOT / "maps" / name, installed / name)
    monkeypatch.setattr(scene_mod, "_INSTALLED_MAPS", installed)
    assert scene_mod.scene_dir() == installed
    assert scene_mod.project_scene_names() == ["straight"]
    assert scene_mod.resolve_scene("straight").network == installed / "straight.net.xml"
