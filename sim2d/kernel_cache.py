"""Source digests over a module's project imports, and numba cache stamps that use them.

numba's on-disk cache (``cache=True``) checks a kernel against its own file
only: a kernel that calls a kernel in another file keeps its old machine code
after that other file changes (numba issues 1833 and 9483; numba 0.68 still
does). Here a project module's *sources* are the module and every project
module it imports at module level, transitively: parsed with :mod:`ast`,
never imported, and resolved only to files inside the project's packages
(the folders beside ``sim2d`` with an ``__init__.py``), so third-party code is
not walked. Imports inside functions are left out: compiled code sees only
module globals.

:func:`install` (called by ``sim2d`` and ``leader`` on import) makes numba
stamp the cache of every kernel in a project file with its sources' digest as
well as its own file's, so an edit anywhere a kernel reaches recompiles it.
It patches numba when numba loads, so that code that never compiles (map
import) does not pay for importing numba. The search's generated module
(:mod:`leader.despot.search`) names itself after the same digest.

Cost: parsing is memoised per file on its modification time and size; a
digest of the driving model's nine files takes about 0.1 ms once parsed.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib.util
import os
import sys
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
"""The folder that holds the project's packages (``sim2d``, ``leader``, ``viz``)."""

_CACHING = "numba.core.caching"


def sources(files, root: Path = ROOT) -> list[Path]:
    """The files and every project module they import at module level, transitively (sorted).

    Args:
        files: Python source files inside ``root``'s packages.
        root: the folder holding the project's packages.
    """
    return sorted(_walk(files, Path(root).resolve()))


def sources_digest(files, root: Path = ROOT) -> str:
    """SHA-256 (hex) of :func:`sources`: each file's path relative to ``root`` and its content."""
    root = Path(root).resolve()
    skip = len(str(root)) + 1
    h = hashlib.sha256()
    for path, digest in sorted(_walk(files, root).items()):
        h.update(str(path)[skip:].replace(os.sep, "/").encode() + b"\0" + digest + b"\0")
    return h.hexdigest()


def _walk(files, root: Path) -> dict[Path, bytes]:
    """Each file of the closure -> the SHA-256 of its content."""
    todo = [Path(f).resolve() for f in files]  # _parse's paths are resolved already
    seen: dict[Path, bytes] = {}
    while todo:
        path = todo.pop()
        if path not in seen:
            seen[path], imported = _parsed(path, root)
            todo.extend(imported)
    return seen


def is_project_file(path, root: Path = ROOT) -> bool:
    """Whether ``path`` lies in one of ``root``'s packages."""
    try:
        rel = Path(path).resolve().relative_to(Path(root).resolve())
    except ValueError:
        return False
    return len(rel.parts) > 1 and (Path(root) / rel.parts[0] / "__init__.py").is_file()


def _parsed(path: Path, root: Path) -> tuple[bytes, tuple[Path, ...]]:
    st = os.stat(path)
    return _parse(path, root, st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=None)
def _parse(path: Path, root: Path, mtime_ns: int, size: int) -> tuple[bytes, tuple[Path, ...]]:
    """(SHA-256 of the file, the project files its module-level imports name); keyed on the file's stat."""
    data = path.read_bytes()
    package = path.parent.relative_to(root).parts
    found: list[Path] = []
    for node in _module_level(ast.parse(data, filename=str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                found += _resolve(root, alias.name.split("."), ())
        elif isinstance(node, ast.ImportFrom):
            base = list(package[:len(package) - node.level + 1]) if node.level else []
            parts = base + (node.module.split(".") if node.module else [])
            found += _resolve(root, parts, tuple(a.name for a in node.names))
    return hashlib.sha256(data).digest(), tuple(dict.fromkeys(found))


def _module_level(tree: ast.Module):
    """Every statement that runs on import: the module body and its if/try/with blocks, not function bodies."""
    todo = list(tree.body)
    while todo:
        node = todo.pop()
        yield node
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            todo.extend(child for child in ast.iter_child_nodes(node) if isinstance(child, ast.stmt))
            if isinstance(node, ast.Try):
                todo.extend(s for handler in node.handlers for s in handler.body)


def _resolve(root: Path, parts: list[str], names: tuple[str, ...]) -> list[Path]:
    """The project files ``from PARTS import NAMES`` (or ``import PARTS``) binds names from."""
    if not parts or not (root / parts[0] / "__init__.py").is_file():
        return []  # not one of the project's packages
    target = root.joinpath(*parts)
    if target.with_suffix(".py").is_file():
        return [target.with_suffix(".py")]
    if not (target / "__init__.py").is_file():
        return []
    out = []
    for name in names:
        sub = target / name
        if sub.with_suffix(".py").is_file():
            out.append(sub.with_suffix(".py"))
        elif (sub / "__init__.py").is_file():
            out.append(sub / "__init__.py")
        else:  # a name the package itself defines
            out.append(target / "__init__.py")
    return out if names else [target / "__init__.py"]


# ---------------------------------------------------------------------- numba's cache stamps
class _StampedWithSources:
    """Mixed into numba's file-backed cache locators: a project file's stamp also holds its sources' digest."""

    def get_source_stamp(self):
        stamp = super().get_source_stamp()
        if is_project_file(self._py_file):
            return stamp, sources_digest([self._py_file])
        return stamp


def _patch(caching) -> None:
    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
    mixin = getattr(caching, "_SourceFileBackedLocatorMixin", None)
    if impl is None or mixin is None or not isinstance(getattr(impl, "_locator_classes", None), list):
        warnings.warn("numba's cache locators moved: a cached kernel is checked against its own file only; "
                      "delete the __pycache__ folders after editing a kernel that others call")
        return
    impl._locator_classes[:] = [
        cls if issubclass(cls, _StampedWithSources) or not issubclass(cls, mixin)
        else type(cls.__name__, (_StampedWithSources, cls), {"__module__": __name__})
        for cls in impl._locator_classes
    ]


class _PatchOnLoad:
    """A meta path finder and loader: finds numba's caching module through the other finders and patches it
    once it has run."""

    def find_spec(self, fullname, path, target=None):
        if fullname != _CACHING:
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(fullname)
        if spec is not None and spec.loader is not None:
            self._loader = spec.loader
            spec.loader = self
        return spec

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module):
        self._loader.exec_module(module)
        _patch(module)


def install() -> None:
    """Make numba's cache stamps of project kernels cover their sources (idempotent)."""
    if _CACHING in sys.modules:
        _patch(sys.modules[_CACHING])
    elif not any(isinstance(f, _PatchOnLoad) for f in sys.meta_path):
        sys.meta_path.insert(0, _PatchOnLoad())
