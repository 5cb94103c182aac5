"""Scenes on the real OpenStreetMap extracts (SUMMIT's three places): the generalisation set.

Each ``.osm`` in the SUMMIT folder (``../shared/maps/summit`` beside the
checkout, or ``LEADER_SUMMIT_DIR``) is imported once with netconvert into a
cache folder; routes are chosen on its lane graph from entry lanes (no lane
leads into them) to exit lanes (none leads on), spread out: the drive whose
goal lies farthest from its start first, then each next one as far as possible
from the starts and goals already taken (and from its own start). A scene file (``summit_NAME.toml``) is written beside the network, so
worker processes load it like any other scene. Everything is deterministic.

    scenes = summit_scenes(cache_dir())      # [] with a message where the extracts are absent
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from leader.evaluation.protocol import SceneRef

# (file stem, left-hand traffic) of the paper's three places.
SUMMIT_MAPS = (("magic", True), ("meskel_square", False), ("highway", True))
ROUTES_PER_MAP = 5
MIN_ROUTE_LENGTH = 150.0  # [m]: more than an episode of the protocol drives
MIN_START_GOAL = 100.0  # [m]: straight-line distance from a route's start to its goal, where there are such
CROWD = {"num_cars": 75, "num_bikes": 25, "num_pedestrians": 10}
# Route seeds of the generated scenes (the project scenes use 1xx for train, 2xx for test).
SEED_BASE = 301


class SummitMissing(RuntimeError):
    """The real extracts are not where they were looked for."""


def summit_dir() -> Path:
    """Where the SUMMIT extracts are: ``LEADER_SUMMIT_DIR`` or ``../shared/maps/summit`` beside the checkout."""
    env = os.environ.get("LEADER_SUMMIT_DIR")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2].parent / "shared" / "maps" / "summit"


def cache_dir() -> Path:
    """The imported networks and generated scenes (outside the checkout)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "leader-py" / "summit"


@dataclass(frozen=True)
class RouteChoice:
    """A route picked on a real map."""

    start: tuple[float, float]
    goal: tuple[float, float]
    start_heading: float
    length: float


def _lane_point(graph, lane: int, s: float) -> tuple[np.ndarray, float]:
    poly = graph.polyline(lane)
    s = float(np.clip(s, 0.0, poly.length))
    return np.asarray(poly.point_at(s), dtype=np.float64).reshape(2), float(np.asarray(poly.heading_at(s)))


def choose_routes(graph, num_routes: int = ROUTES_PER_MAP, min_length: float = MIN_ROUTE_LENGTH) -> list[RouteChoice]:
    """Up to ``num_routes`` spread-out drives from entry lanes to exit lanes of ``graph``.

    Raises:
        ValueError: no entry-to-exit drive of at least ``min_length`` metres.
    """
    from sim2d.errors import MapError

    nodes = graph.graph.nodes
    ng = graph.next_graph
    lanes = [i for i in range(graph.num_lanes) if not nodes[i]["is_junction"] and nodes[i]["length"] >= 10.0]
    entries = [i for i in lanes if ng.in_degree(i) == 0]
    exits = [i for i in lanes if ng.out_degree(i) == 0]
    options = []
    for a in entries:
        start, heading = _lane_point(graph, a, 3.0)
        for b in exits:
            goal, _ = _lane_point(graph, b, nodes[b]["length"] - 3.0)
            try:
                path = graph.route(start, goal, start_heading=heading)
            except MapError:
                continue
            if path.length >= min_length:
                options.append(RouteChoice((round(float(start[0]), 2), round(float(start[1]), 2)),
                                           (round(float(goal[0]), 2), round(float(goal[1]), 2)),
                                           round(heading, 4), float(path.length)))
    if not options:
        raise ValueError(f"{graph.source}: no drive from an entry to an exit lane of at least {min_length:g} m")
    # Drives that come back out where they went in (a U-turn at a roundabout) say little: prefer
    # goals far from their start.
    far = [r for r in options if math.dist(r.start, r.goal) >= MIN_START_GOAL]
    options = sorted(far or options, key=lambda r: (-math.dist(r.start, r.goal), r.start, r.goal))
    chosen = [options[0]]
    while len(chosen) < min(num_routes, len(options)):
        def spread(r: RouteChoice) -> tuple:
            ds = min(math.dist(r.start, c.start) for c in chosen)
            dg = min(math.dist(r.goal, c.goal) for c in chosen)
            return (ds + dg + math.dist(r.start, r.goal), r.length)

        # A new entry lane while there is one, then any.
        used = {c.start for c in chosen}
        rest = [r for r in options if r.start not in used] or [r for r in options if r not in chosen]
        chosen.append(max(rest, key=spread))
    return chosen


def _toml_scene(name: str, network: str, lefthand: bool, routes: list[RouteChoice], source: Path) -> str:
    lines = [f"# Generated by leader.evaluation.summit from {source.name} (OpenStreetMap, ODbL 1.0).",
             f'name = "{name}"', f'network = "{network}"', f'traffic = "{"left" if lefthand else "right"}"', "",
             "[crowd]"]
    lines += [f"{k} = {v}" for k, v in CROWD.items()]
    for k, r in enumerate(routes):
        lines += ["", "[[routes]]", f'name = "test-{k}"', 'split = "test"',
                  f"start = [{r.start[0]:.2f}, {r.start[1]:.2f}]", f"goal = [{r.goal[0]:.2f}, {r.goal[1]:.2f}]",
                  f"start_heading = {r.start_heading:.4f}", f"seed = {SEED_BASE + k}",
                  f"# {r.length:.0f} m"]
    return "\n".join(lines) + "\n"


def summit_scene(osm: Path, lefthand: bool, cache: Path) -> SceneRef:
    """Import one extract (once) and write its scene file; the scene's reference."""
    from sim2d.lane_graph import load_lane_graph
    from sim2d.osm_import import import_osm
    from sim2d.scene import load_scene

    stem = osm.stem
    cache.mkdir(parents=True, exist_ok=True)
    net = cache / f"{stem}.net.xml"
    scene_path = cache / f"summit_{stem}.toml"
    if not net.is_file() or net.stat().st_mtime < osm.stat().st_mtime:
        import_osm(osm, net, lefthand=lefthand)
    text = _toml_scene(f"summit_{stem}", net.name, lefthand, choose_routes(load_lane_graph(net)), osm)
    if not scene_path.is_file() or scene_path.read_text() != text:
        tmp = scene_path.with_suffix(".tmp")
        tmp.write_text(text)
        os.replace(tmp, scene_path)
    load_scene(scene_path)  # the same checks a worker will make
    return SceneRef(f"summit-{stem}", str(scene_path))


def summit_scenes(folder: Path | None = None, cache: Path | None = None) -> list[SceneRef]:
    """The generalisation scenes, one per extract present.

    Raises:
        SummitMissing: the folder or its extracts are absent (the message says where it looked).
    """
    folder = summit_dir() if folder is None else Path(folder)
    cache = cache_dir() if cache is None else Path(cache)
    present = [(folder / f"{stem}.osm", lh) for stem, lh in SUMMIT_MAPS if (folder / f"{stem}.osm").is_file()]
    if not present:
        raise SummitMissing(f"the real OpenStreetMap extracts are not at {folder} (../shared/maps/summit beside "
                            "the checkout, or set LEADER_SUMMIT_DIR); the generalisation set is skipped")
    return [summit_scene(osm, lh, cache) for osm, lh in present]
