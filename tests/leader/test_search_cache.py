"""The compiled search's name follows every file the driving model's step reaches, and nothing else."""

import shutil
from pathlib import Path

import pytest

from leader.despot import search
from leader.driving.planner import make_model
from sim2d import kernel_cache


@pytest.fixture(scope="module")
def model():
    return make_model(20, 6, 8)


@pytest.fixture
def tree(tmp_path) -> Path:
    for package in ("sim2d", "leader", "viz"):
        shutil.copytree(kernel_cache.ROOT / package, tmp_path / package,
                        ignore=shutil.ignore_patterns("__pycache__", "data"))
    return tmp_path


def edit(path: Path) -> None:
    path.write_text(path.read_text() + "\n# an edit\n")


def test_the_key_of_a_copy_is_the_key_of_the_checkout(model, tree):
    assert search._generated_source(model, tree)[1] == search._generated_source(model)[1]


@pytest.mark.parametrize("changed", ["sim2d/paths.py", "sim2d/gamma.py", "sim2d/kinematics.py",
                                     "sim2d/collision.py", "sim2d/motion.py", "leader/despot/tree.py"])
def test_an_edit_to_a_file_the_step_reaches_changes_the_key(model, tree, changed):
    before = search._generated_source(model, tree)[1]
    edit(tree / changed)
    assert search._generated_source(model, tree)[1] != before


@pytest.mark.parametrize("unrelated", ["leader/evaluation/tables.py", "viz/app.py", "sim2d/scene.py"])
def test_an_edit_elsewhere_keeps_the_key(model, tree, unrelated):
    before = search._generated_source(model, tree)[1]
    edit(tree / unrelated)
    assert search._generated_source(model, tree)[1] == before
