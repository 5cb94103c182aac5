"""Shared fixtures: where the real maps are, and small OSM files written on the fly."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# A parallel worker (make test) gets one BLAS / OpenMP thread, unless the user set more, as the project's
# own worker processes do (leader.workers.single_threaded_children): with one worker per core, torch's
# and BLAS's thread pools in each of them would oversubscribe the cores, and their spinning threads slow
# every worker down. Set before the test modules import torch or numpy; their subprocesses inherit it.
if os.environ.get("PYTEST_XDIST_WORKER"):
    for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

# The real extracts live beside the checkout (../shared/maps/summit); LEADER_SUMMIT_DIR points elsewhere.
SUMMIT_DIR = Path(os.environ.get("LEADER_SUMMIT_DIR", ROOT.parent / "shared" / "maps" / "summit"))
# (name, traffic is left-hand) of the paper's three places.
SUMMIT_MAPS = (("magic", True), ("meskel_square", False), ("highway", True))


# The browser test skips where Debian's chromium is missing; the summary then says so
# loudly (the short skip line alone reads like a pass). With LEADER_REQUIRE_BROWSER=1
# (CI) it fails instead.
BROWSER_TEST = "tests/viz/test_browser.py"
REQUIRE_BROWSER = os.environ.get("LEADER_REQUIRE_BROWSER") == "1"


def pytest_collection_modifyitems(config, items):
    # Under parallel workers (make test) the slow tests are handed out first, so that the run does not end
    # on one long test while the other workers wait. A plain pytest run keeps the files' order.
    if os.environ.get("PYTEST_XDIST_WORKER"):
        items.sort(key=lambda item: item.get_closest_marker("slow") is None)


def pytest_unconfigure(config):
    # After pytest's own last line, so that the banner is what the terminal ends with.
    reporter = config.pluginmanager.get_plugin("terminalreporter")
    if reporter is None:
        return
    skipped = [r for r in reporter.stats.get("skipped", []) if r.nodeid.startswith(BROWSER_TEST)]
    if not skipped:
        return
    longrepr = skipped[0].longrepr
    reason = longrepr[2] if isinstance(longrepr, tuple) else str(longrepr)
    reporter.write_sep("!", "THE BROWSER TEST DID NOT RUN", red=True, bold=True)
    reporter.write_line(f"{len(skipped)} test(s) in {BROWSER_TEST} skipped: {reason.removeprefix('Skipped: ')}",
                        red=True, bold=True)
    reporter.write_line("The page was not tested. Install Debian's chromium and run the tests again:",
                        red=True, bold=True)
    reporter.write_line("    sudo apt-get install chromium        (as root: apt-get install chromium)", bold=True)
    reporter.write_sep("!", red=True, bold=True)


@pytest.fixture(scope="session")
def summit_dir() -> Path:
    """The SUMMIT OpenStreetMap extracts, or a skip where they are absent."""
    if not (SUMMIT_DIR / "magic.osm").is_file():
        pytest.skip(f"real OSM extracts not found at {SUMMIT_DIR} "
                    "(../shared/maps/summit beside the checkout, or set LEADER_SUMMIT_DIR)")
    return SUMMIT_DIR


def write_osm(path: Path, nodes: dict[int, tuple[float, float]], ways: list[tuple[list[int], dict[str, str]]]) -> Path:
    """Write a small OSM XML file.

    Args:
        nodes: id -> (x, y) in metres around (lat 1.3, lon 103.8); converted
            with an equirectangular approximation.
        ways: (node ids, tags) per way.
    """
    import math

    lat0, lon0 = 1.3, 103.8
    m_per_deg = 111_320.0
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', '<osm version="0.6" generator="tests">']
    for nid, (x, y) in nodes.items():
        lat = lat0 + y / m_per_deg
        lon = lon0 + x / (m_per_deg * math.cos(math.radians(lat0)))
        lines.append(f'  <node id="{nid}" lat="{lat:.8f}" lon="{lon:.8f}" version="1"/>')
    for k, (refs, tags) in enumerate(ways, start=1):
        lines.append(f'  <way id="{k}" version="1">')
        lines += [f'    <nd ref="{r}"/>' for r in refs]
        lines += [f'    <tag k="{a}" v="{b}"/>' for a, b in tags.items()]
        lines.append("  </way>")
    lines.append("</osm>")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


# A plain four-way crossing: two two-lane-per-direction roads, each arm ARM metres long.
CROSSING_ARM = 120.0  # [m]: straight drives across are 240 m, more than a scene's shortest route
CROSSING_TAGS = {"highway": "primary", "lanes": "2", "maxspeed": "40"}


def write_crossing(path: Path, arm: float = CROSSING_ARM) -> Path:
    """An OSM file of a four-way crossing with arms ``arm`` metres long (two ways crossing at node 5)."""
    nodes = {1: (-arm, 0.0), 2: (arm, 0.0), 3: (0.0, -arm), 4: (0.0, arm), 5: (0.0, 0.0)}
    return write_osm(path, nodes, [([1, 5, 2], CROSSING_TAGS), ([3, 5, 4], CROSSING_TAGS)])


@pytest.fixture
def one_thread():
    """Torch on one thread for the test: small networks run fastest so, and a shared machine's other threads only slow them."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def place_blind_car(exo, start, heading: float, path, n: int, speed: float) -> None:
    """Make slot 0 of a world's exo-agents one car (id 999), blind to the ego, at ``start`` [m] heading
    ``heading`` [rad] at ``speed`` [m/s], with a single candidate path: ``path`` (fixed-spacing
    points, ``n`` of them valid), its final intention."""
    exo.valid[0] = True
    exo.agent_id[0] = 999
    exo.kind[0] = 0  # a car (sim2d.gamma.CAR)
    exo.xy[0] = start
    exo.heading[0] = heading
    exo.speed[0] = exo.pref_speed[0] = speed
    exo.length[0], exo.width[0] = 4.5, 1.8
    exo.cand_points[0] = float("nan")
    exo.cand_points[0, 0] = path
    exo.cand_n[0] = 0
    exo.cand_n[0, 0] = n
    exo.intent[0] = 0
    exo.progress[0] = 0.0
    exo.is_final[0] = True
    exo.sees_ego[0] = False


def checkpoint_with_and_without(tmp_path: Path, net, field: str):
    """A fresh learner of NetConfig ``net`` saved as ``new.pt``, and ``old.pt``: the same tensors, saved as a
    checkpoint from before ``field`` existed would be (its net metadata without it).

    Returns ``(new_path, old_path, tensors, meta)``, the last two as ``new.pt`` loads.
    """
    from leader.learning.checkpoint import load_checkpoint, save_checkpoint
    from leader.learning.learner import Learner, LearnerConfig

    learner = Learner(net, LearnerConfig(), seed=0)
    path = save_checkpoint(tmp_path / "new.pt", learner.tensors(), learner.meta())
    tensors, meta = load_checkpoint(path)
    old_meta = {**meta, "net": {k: v for k, v in meta["net"].items() if k != field}}
    return path, save_checkpoint(tmp_path / "old.pt", tensors, old_meta), tensors, meta
