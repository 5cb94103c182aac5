"""numba's cache follows the files a kernel reaches: an edit to a callee in another file recompiles the caller."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

from sim2d import kernel_cache

ROOT = kernel_cache.ROOT

CALLEE = "import numba\n\n\n@numba.njit(cache=True)\ndef g(x):\n    return x + 1\n"
CALLER = ("import numba\n\nfrom sim2d import _callee\n\n\n@numba.njit(cache=True)\ndef f(x):\n"
          "    return 10 * _callee.g(x)\n")


def test_sources_follow_module_level_project_imports_only():
    got = {p.relative_to(ROOT).as_posix() for p in kernel_cache.sources([ROOT / "sim2d" / "motion.py"])}
    assert {"sim2d/motion.py", "sim2d/paths.py", "sim2d/gamma.py", "sim2d/crowd.py", "sim2d/spatial.py"} <= got
    assert all(p.startswith("sim2d/") for p in got)  # numba and numpy are not walked
    # lane_graph imports sumolib inside a function, and nothing of the project's kernels
    assert "sim2d/lane_graph.py" not in got


def test_a_callee_edit_in_another_file_recompiles_the_cached_caller(tmp_path):
    pkg = tmp_path / "sim2d"
    pkg.mkdir()
    for name in ("__init__.py", "kernel_cache.py"):
        shutil.copy(ROOT / "sim2d" / name, pkg / name)
    (pkg / "_callee.py").write_text(CALLEE)
    (pkg / "_caller.py").write_text(CALLER)
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    env.pop("NUMBA_CACHE_DIR", None)

    def run() -> str:
        code = "from sim2d import _caller; print(_caller.f(1))"
        return subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path, capture_output=True, text=True,
                              check=True, timeout=120).stdout.strip()

    assert run() == "20"
    assert list((pkg / "__pycache__").glob("_caller.f-*.nbi"))  # it was cached
    (pkg / "_callee.py").write_text(CALLEE.replace("x + 1", "x + 2"))
    assert run() == "30"
