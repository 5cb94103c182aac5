"""Dependencies point one way: the import graph of the project's code, read from its source.

Every module is parsed with :mod:`ast`; every import counts, also those inside
functions (the project imports heavy modules lazily, and a lazy import that
runs upward is still a cycle waiting to happen), and relative imports are
resolved against the importing module's package. An import from a layer to a
higher one fails the test with the offending edge and its line.
"""

from __future__ import annotations

import ast
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Lowest first. A module may import its own layer and those below it; the most
# specific prefix decides a module's layer.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("sim2d",),
    ("leader",),  # the package's own __init__
    ("leader.despot",),
    ("leader.observation", "leader.belief", "leader.attention", "leader.metrics"),
    ("leader.driving",),
    ("leader.learning",),
    ("leader.rl",),
    ("leader.evaluation",),
    ("leader.api",),  # the notebook surface over all of leader
    ("viz",),
    ("leader_cli", "bench", "maps"),
)


def module_name(root: Path, path: Path) -> str:
    """``leader.driving.loop`` for ``root/leader/driving/loop.py``; a package is named by its ``__init__``."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules_of(root: Path, tops: tuple[str, ...]) -> dict[str, Path]:
    """Every module under the top-level folders ``tops`` of ``root``, by name."""
    found = {}
    for top in tops:
        for path in sorted((root / top).rglob("*.py")):
            if "__pycache__" not in path.parts:  # also holds the search's generated modules
                found[module_name(root, path)] = path
    return found


def imports_of(name: str, path: Path, known: set[str]) -> list[tuple[str, int]]:
    """(imported module, line) for every import in a module, relative ones resolved.

    ``from X import Y`` counts as an import of ``X.Y`` where that is a module in
    ``known``, else of ``X``.
    """
    tree = ast.parse(path.read_text(), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".") if package else []
                if node.level - 1 >= len(parts):
                    raise ValueError(f"{path}:{node.lineno}: relative import beyond the top-level package")
                base = parts[: len(parts) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module
            for alias in node.names:
                sub = f"{source}.{alias.name}"
                out.append((sub if sub in known else source, node.lineno))
    return out


def layer_of(module: str, layers=LAYERS) -> int | None:
    """Index of the layer of ``module`` (its most specific prefix), None outside the project."""
    best, best_len = None, -1
    for index, prefixes in enumerate(layers):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best_len:
                best, best_len = index, len(prefix)
    return best


def upward_imports(root: Path, layers=LAYERS) -> list[str]:
    """``path:line: A imports B`` for every import from a layer to a higher one."""
    tops = tuple(dict.fromkeys(p.split(".")[0] for prefixes in layers for p in prefixes))
    modules = modules_of(root, tuple(t for t in tops if (root / t).is_dir()))
    known = set(modules)
    bad = []
    for name, path in modules.items():
        mine = layer_of(name, layers)
        for target, line in imports_of(name, path, known):
            theirs = layer_of(target, layers)
            if theirs is not None and mine is not None and theirs > mine:
                bad.append(f"{path.relative_to(root)}:{line}: {name} imports {target}, a higher layer")
    return bad


def test_imports_point_down_the_layers():
    assert upward_imports(ROOT) == []


def test_planner_entry_points_resolve_and_stay_below_the_evaluation():
    from leader import attention

    evaluation = layer_of("leader.evaluation")
    for spec in attention.PLANNERS:
        module = spec.entry_point.partition(":")[0]
        assert layer_of(module) is not None and layer_of(module) <= evaluation, spec
        assert callable(spec.constructor()), spec


def _write(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


# pkg/low/other.py in a tree whose other modules import only downward, and what the checker says of it.
OTHER_CASES = (
    ("import os\n\n\ndef f():\n    from ..high import top\n", 5, "pkg.high.top"),
    ("from .core.util import x\n", 1, "pkg.low.core.util"),
    ("from . import core\n", 1, "pkg.low.core"),
    ("import numpy\nfrom .. import high\n", 2, "pkg.high"),
    ("import numpy\nfrom pkg.low import other\n", None, None),
)


@pytest.mark.parametrize("source, line, target", OTHER_CASES)
def test_the_checker_finds_upward_edges_in_functions_and_relative_imports(tmp_path, source, line, target):
    layers = (("pkg.low",), ("pkg.low.core",), ("pkg.high",))
    _write(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/low/__init__.py": "from . import other\n",
        "pkg/low/other.py": source,
        "pkg/low/core/__init__.py": "",
        "pkg/low/core/util.py": "from pkg.low import other\n",
        "pkg/high/__init__.py": "",
        "pkg/high/top.py": "from pkg.low.core import util\nimport pkg.low.other\n",
    })
    expected = [] if target is None else [f"pkg/low/other.py:{line}: pkg.low.other imports {target}, a higher layer"]
    assert upward_imports(tmp_path, layers) == expected


def test_the_checker_rejects_a_relative_import_out_of_the_tree(tmp_path):
    _write(tmp_path, {"low/__init__.py": "", "low/a.py": "from .. import b\n"})
    with pytest.raises(ValueError, match="beyond the top-level package"):
        upward_imports(tmp_path, (("low",),))


def test_the_registry_module_resolves_entry_points_lazily():
    # leader.attention must not import leader.learning when it is imported (only when the planner is made).
    source = importlib.util.find_spec("leader.attention").origin
    imported = {t for t, _ in imports_of("leader.attention", Path(source), set())}
    assert not any(t.startswith("leader.learning") for t in imported), imported
