"""Scenes made from a lane graph: spread-out ego routes, a train / test split, and the scene file's text.

Routes run from entry lanes (no lane leads into them) to exit lanes (none
leads on), spread out: the drive whose goal lies farthest from its start
first, then each next one as far as possible from the starts and goals
already taken (and from its own start). Nothing here draws random numbers, so
the same network and settings give the same file, byte for byte::

    graph = load_lane_graph("my.net.xml")
    routes = choose_routes(graph, num_routes=10)
    text = scene_text("my", "my.net.xml", graph.lefthand, split_routes(routes, test_share=0.5), CROWD)
    write_scene("my.net.xml", "my.toml")     # the same in one call, written atomically
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from sim2d.errors import MapError

MIN_ROUTE_LENGTH = 150.0  # [m]: more than an episode of the evaluation protocol drives
MIN_START_GOAL = 100.0  # [m]: straight-line distance from a route's start to its goal, where there are such
MIN_LANE_LENGTH = 10.0  # [m]: shorter entry / exit lanes are stubs, not roads
LANE_END_MARGIN = 3.0  # [m]: starts and goals lie this far inside their lanes
CROWD = {"num_cars": 75, "num_bikes": 25, "num_pedestrians": 10}
"""The crowd of a written scene unless told otherwise (counts of cars, bikes and pedestrians)."""


@dataclass(frozen=True)
class RouteChoice:
    """A drive picked on a lane graph.

    Attributes:
        start: (x, y) start point [m], rounded to 0.01 m.
        goal: (x, y) goal point [m], rounded to 0.01 m.
        start_heading: direction of travel at the start [rad], rounded to 1e-4.
        length: the drive's length along the lanes [m].
    """

    start: tuple[float, float]
    goal: tuple[float, float]
    start_heading: float
    length: float


@dataclass(frozen=True)
class SceneRoute:
    """A chosen route with its place in the scene file.

    Attributes:
        route: where it runs.
        name: its name in the scene (``train-0``, ``test-3``).
        split: ``train`` or ``test``.
        seed: the seed of its crowd set-up.
    """

    route: RouteChoice
    name: str
    split: str
    seed: int


def _lane_point(graph, lane: int, s: float) -> tuple[np.ndarray, float]:
    poly = graph.polyline(lane)
    s = float(np.clip(s, 0.0, poly.length))
    return np.asarray(poly.point_at(s), dtype=np.float64).reshape(2), float(np.asarray(poly.heading_at(s)))


def _all_drives(graph) -> tuple[list[RouteChoice], float]:
    """Every entry-to-exit drive the graph's router finds, and the longest one's length [m] (0 where none)."""
    nodes = graph.graph.nodes
    ng = graph.next_graph
    lanes = [i for i in range(graph.num_lanes)
             if not nodes[i]["is_junction"] and nodes[i]["length"] >= MIN_LANE_LENGTH]
    entries = [i for i in lanes if ng.in_degree(i) == 0]
    exits = [i for i in lanes if ng.out_degree(i) == 0]
    drives = []
    for a in entries:
        start, heading = _lane_point(graph, a, LANE_END_MARGIN)
        for b in exits:
            goal, _ = _lane_point(graph, b, nodes[b]["length"] - LANE_END_MARGIN)
            try:
                path = graph.route(start, goal, start_heading=heading)
            except MapError:
                continue
            drives.append(RouteChoice((round(float(start[0]), 2), round(float(start[1]), 2)),
                                      (round(float(goal[0]), 2), round(float(goal[1]), 2)),
                                      round(heading, 4), float(path.length)))
    return drives, max((d.length for d in drives), default=0.0)


def choose_routes(graph, num_routes: int, min_length: float = MIN_ROUTE_LENGTH) -> list[RouteChoice]:
    """Up to ``num_routes`` spread-out drives of at least ``min_length`` [m] from entry lanes to exit lanes.

    Raises:
        MapError: ``num_routes`` below 1, or no entry-to-exit drive of at
            least ``min_length`` metres (the message names the longest found).
    """
    if num_routes < 1:
        raise MapError(graph.source, f"the number of routes must be at least 1, not {num_routes}")
    drives, longest = _all_drives(graph)
    options = [r for r in drives if r.length >= min_length]
    if not options:
        found = (f"the longest found is {longest:.0f} m" if drives
                 else "no exit lane can be reached from an entry lane")
        raise MapError(graph.source, f"no drive from an entry to an exit lane of at least {min_length:g} m "
                                     f"({found}); export a larger area")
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


def num_test(num_routes: int, test_share: float) -> int:
    """How many of ``num_routes`` routes a ``test_share`` holds out: ``floor(num_routes * test_share)``.

    Rounded down, so that a scene of one route (and a share below 1) keeps it for training.
    """
    if not 0.0 <= test_share <= 1.0:
        raise ValueError(f"the test share must lie in [0, 1], not {test_share}")
    return math.floor(num_routes * test_share + 1e-9)


def split_routes(routes: Sequence[RouteChoice], test_share: float, seed: int = 0) -> list[SceneRoute]:
    """Name, split and seed the routes: :func:`num_test` of them held out, spread over the list.

    Route ``k`` (in the order given, the chooser's spread order) is held out
    where the running count of test routes steps up, so train and test
    routes interleave; it gets crowd seed ``seed + k``.
    """
    out = []
    counts = {"train": 0, "test": 0}
    for k, route in enumerate(routes):
        split = "test" if num_test(k + 1, test_share) > num_test(k, test_share) else "train"
        out.append(SceneRoute(route, f"{split}-{counts[split]}", split, seed + k))
        counts[split] += 1
    return out


def scene_text(name: str, network: str, lefthand: bool, routes: Sequence[SceneRoute],
               crowd: Mapping[str, object], header: str) -> str:
    """A scene file's TOML text (see :mod:`sim2d.scene`).

    Args:
        name: the scene's name.
        network: the network file, relative to the scene file.
        lefthand: True for left-hand traffic.
        routes: the routes, in file order.
        crowd: the scene's crowd settings (name -> number).
        header: the first line's comment, without the ``#``.
    """
    lines = [f"# {header}", f'name = "{name}"', f'network = "{network}"',
             f'traffic = "{"left" if lefthand else "right"}"', "", "[crowd]"]
    lines += [f"{k} = {v}" for k, v in crowd.items()]
    for r in routes:
        c = r.route
        lines += ["", "[[routes]]", f'name = "{r.name}"', f'split = "{r.split}"',
                  f"start = [{c.start[0]:.2f}, {c.start[1]:.2f}]", f"goal = [{c.goal[0]:.2f}, {c.goal[1]:.2f}]",
                  f"start_heading = {c.start_heading:.4f}", f"seed = {r.seed}",
                  f"# {c.length:.0f} m"]
    return "\n".join(lines) + "\n"


def write_text(path: Path, text: str) -> bool:
    """Write ``text`` to ``path`` atomically, unless it already holds it; whether it wrote."""
    path = Path(path)
    if path.is_file() and path.read_text(encoding="utf-8") == text:
        return False
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return True


@dataclass(frozen=True)
class SceneSpec:
    """What :func:`write_scene` puts in a scene.

    Attributes:
        num_routes: routes to choose (fewer where the map has fewer drives).
        test_share: share of them held out as ``test`` routes, in [0, 1].
        num_cars: cars in the crowd.
        num_bikes: bikes in the crowd.
        num_pedestrians: pedestrians in the crowd.
        seed: route ``k``'s crowd seed is ``seed + k``.
        min_length: the shortest route [m].
    """

    num_routes: int = 10
    test_share: float = 0.5
    num_cars: int = CROWD["num_cars"]
    num_bikes: int = CROWD["num_bikes"]
    num_pedestrians: int = CROWD["num_pedestrians"]
    seed: int = 1
    min_length: float = MIN_ROUTE_LENGTH

    def __post_init__(self):
        if self.num_routes < 1:
            raise ValueError(f"num_routes must be at least 1, not {self.num_routes}")
        num_test(1, self.test_share)
        for what in ("num_cars", "num_bikes", "num_pedestrians", "seed"):
            if getattr(self, what) < 0:
                raise ValueError(f"{what} must be at least 0, not {getattr(self, what)}")
        if not self.min_length > 0:
            raise ValueError(f"min_length must be positive [m], not {self.min_length}")

    def crowd(self) -> dict[str, int]:
        return {"num_cars": self.num_cars, "num_bikes": self.num_bikes, "num_pedestrians": self.num_pedestrians}


def write_scene(network: str | os.PathLike, output: str | os.PathLike, spec: SceneSpec = SceneSpec()) -> Path:
    """Choose routes on ``network`` and write the scene file ``output`` (its name is the file's stem).

    The traffic side is the network's; the network is named relative to the
    scene file, so the two can move together.

    Raises:
        MapError: an unreadable network, or none of the routes asked for.
    """
    from sim2d.lane_graph import load_lane_graph

    network, output = Path(network), Path(output)
    if output.suffix != ".toml":
        raise MapError(output, "a scene file's name must end in .toml")
    graph = load_lane_graph(network)
    routes = split_routes(choose_routes(graph, spec.num_routes, spec.min_length), spec.test_share, spec.seed)
    rel = os.path.relpath(network.resolve(), output.resolve().parent).replace(os.sep, "/")
    header = (f"Generated by leader maps scene from {network.name}: {len(routes)} routes, "
              f"test share {spec.test_share:g}, seed {spec.seed}.")
    write_text(output, scene_text(output.stem, rel, graph.lefthand, routes, spec.crowd(), header))
    return output
