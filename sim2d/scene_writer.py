"""Scenes made from a lane graph: spread-out ego routes, a train / test split, and the scene file's text.

Routes run from entry lanes (no lane leads into them) to exit lanes (none
leads on), spread out: the drive whose goal lies farthest from its start
first, then each next one as far as possible from the starts and goals
already taken (and from its own start). Nothing here draws random numbers, so
the same network and settings give the same file, byte for byte::

    graph = load_lane_graph("my.net.xml")
    routes, notes = choose_split(graph, num_routes=10, test_share=0.5)
    text = scene_text("my", "my.net.xml", graph.lefthand, routes, CROWD, "my scene")
    write_scene("my.net.xml", "my.toml")     # the same in one call, written atomically

Held-out (``test``) routes are held out from the training routes by a rule
that :func:`route_leaks` checks and :func:`choose_split` keeps to: a test
route starts on no road a training route starts on, ends on no road one ends
on, and runs at most :data:`MAX_TEST_OVERLAP` of its length on the stretches
of road any one training route drives. A road is a SUMO edge, all its lanes
side by side: a start one lane over from a training route's lies 3.2 m from
it, and is no new start. Where a map has too few such drives, fewer test
routes are written, and the notes say why.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from sim2d.errors import MapError

MIN_ROUTE_LENGTH = 150.0  # [m]: more than an episode of the evaluation protocol drives
MIN_START_GOAL = 100.0  # [m]: straight-line distance from a route's start to its goal, where there are such
MIN_LANE_LENGTH = 10.0  # [m]: shorter entry / exit lanes are stubs, not roads
LANE_END_MARGIN = 3.0  # [m]: starts and goals lie this far inside their lanes
CROWD = {"num_cars": 75, "num_bikes": 25, "num_pedestrians": 10}
"""The crowd of a written scene unless told otherwise (counts of cars, bikes and pedestrians)."""
MAX_TEST_OVERLAP = 0.5
"""The largest share of a held-out route's length that may run on the roads of any one training route.

Overlap is measured along the test route: its path is sampled every
:data:`OVERLAP_STEP` metres, each sample is placed on the lane of the path it
lies on, and it counts as shared with a training route where that route's
path covers the same stretch of the same road (SUMO edge, any of its lanes
side by side, junction lanes by their own internal edge), within one step.
The share is the shared samples over all samples, taken against each training
route on its own; the largest must not exceed this. Driving the other way on a
two-way road, or across a training route at a junction, shares nothing.
"""
OVERLAP_STEP = 1.0  # [m]: spacing of the samples along a route that the overlap counts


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
        note: a comment line above it in the file (what it drives), or none.
    """

    route: RouteChoice
    name: str
    split: str
    seed: int
    note: str = ""


def _lane_point(graph, lane: int, s: float) -> tuple[np.ndarray, float]:
    poly = graph.polyline(lane)
    s = float(np.clip(s, 0.0, poly.length))
    return np.asarray(poly.point_at(s), dtype=np.float64).reshape(2), float(np.asarray(poly.heading_at(s)))


def _drives(graph) -> list[tuple[RouteChoice, object]]:
    """Every entry-to-exit drive the graph's router finds, with its path (a ``LanePath``)."""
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
            drives.append((RouteChoice((round(float(start[0]), 2), round(float(start[1]), 2)),
                                       (round(float(goal[0]), 2), round(float(goal[1]), 2)),
                                       round(heading, 4), float(path.length)), path))
    return drives


def _options(graph, min_length: float) -> tuple[list[RouteChoice], dict[RouteChoice, object]]:
    """The drives of at least ``min_length`` [m] in the chooser's order (farthest goal first), and their paths.

    Raises:
        MapError: no entry-to-exit drive of at least ``min_length`` metres
            (the message names the longest found).
    """
    drives = _drives(graph)
    paths = {r: path for r, path in drives}
    options = [r for r, _ in drives if r.length >= min_length]
    if not options:
        found = (f"the longest found is {max(r.length for r, _ in drives):.0f} m" if drives
                 else "no exit lane can be reached from an entry lane")
        raise MapError(graph.source, f"no drive from an entry to an exit lane of at least {min_length:g} m "
                                     f"({found}); export a larger area")
    # Drives that come back out where they went in (a U-turn at a roundabout) say little: prefer
    # goals far from their start.
    far = [r for r in options if math.dist(r.start, r.goal) >= MIN_START_GOAL]
    return sorted(far or options, key=lambda r: (-math.dist(r.start, r.goal), r.start, r.goal)), paths


def _spread(r: RouteChoice, chosen: Sequence[RouteChoice]) -> tuple:
    """How far ``r`` lies from the starts and goals ``chosen`` (and its goal from its start): larger is better."""
    ds = min(math.dist(r.start, c.start) for c in chosen)
    dg = min(math.dist(r.goal, c.goal) for c in chosen)
    return (ds + dg + math.dist(r.start, r.goal), r.length)


def _pick(options: Sequence[RouteChoice], chosen: Sequence[RouteChoice],
          allowed: Callable[[RouteChoice], bool] = lambda r: True) -> RouteChoice | None:
    """The next spread-out drive that ``allowed`` lets in: one from a new entry lane while there is one, then any."""
    used = {c.start for c in chosen}
    rest = [r for r in options if r not in chosen]
    if not chosen:
        return next((r for r in rest if allowed(r)), None)
    rest.sort(key=lambda r: _spread(r, chosen), reverse=True)  # stable: ties keep the options' order
    new = next((r for r in rest if r.start not in used and allowed(r)), None)
    return new if new is not None else next((r for r in rest if allowed(r)), None)


def choose_routes(graph, num_routes: int, min_length: float = MIN_ROUTE_LENGTH) -> list[RouteChoice]:
    """Up to ``num_routes`` spread-out drives of at least ``min_length`` [m] from entry lanes to exit lanes.

    Raises:
        MapError: ``num_routes`` below 1, or no entry-to-exit drive of at
            least ``min_length`` metres (the message names the longest found).
    """
    if num_routes < 1:
        raise MapError(graph.source, f"the number of routes must be at least 1, not {num_routes}")
    options, _ = _options(graph, min_length)
    chosen = []
    while len(chosen) < min(num_routes, len(options)):
        chosen.append(_pick(options, chosen))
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
    routes interleave; it gets crowd seed ``seed + k``. This only names: it
    does not hold the test routes to the rule of :func:`route_leaks`, as
    :func:`choose_split` does.
    """
    return _named([(route, _slot(k, test_share)) for k, route in enumerate(routes)], seed)


def _slot(k: int, test_share: float) -> str:
    """The split of the ``k``-th route of a scene: ``test`` where the running count of test routes steps up."""
    return "test" if num_test(k + 1, test_share) > num_test(k, test_share) else "train"


def _named(routes: Sequence[tuple[RouteChoice, str]], seed: int) -> list[SceneRoute]:
    out = []
    counts = {"train": 0, "test": 0}
    for k, (route, split) in enumerate(routes):
        out.append(SceneRoute(route, f"{split}-{counts[split]}", split, seed + k))
        counts[split] += 1
    return out


@dataclass(frozen=True, eq=False)
class _Footprint:
    """Where a route's path runs, road by road (see :data:`MAX_TEST_OVERLAP`).

    Attributes:
        start_road: the SUMO edge of its first lane.
        goal_road: the SUMO edge of its last lane.
        length: the path's length [m].
        roads: (n,) the SUMO edge under each sample, every :data:`OVERLAP_STEP` metres.
        u: (n,) how far along its lane each sample lies, as a share of the lane's length.
        pad: (n,) one step as a share of that lane's length.
    """

    start_road: str
    goal_road: str
    length: float
    roads: np.ndarray
    u: np.ndarray
    pad: np.ndarray

    def covers(self, other: "_Footprint") -> np.ndarray:
        """(n,) bool: which of ``other``'s samples lie on a stretch of road this route drives."""
        # This route's stretches: runs of samples on one road, as [lo, hi] along it.
        cut = np.flatnonzero(self.roads[1:] != self.roads[:-1]) + 1
        covered = np.zeros(len(other.roads), dtype=bool)
        for run in np.split(np.arange(len(self.roads)), cut):
            lo = float((self.u[run] - self.pad[run]).min())
            hi = float((self.u[run] + self.pad[run]).max())
            covered |= (other.roads == self.roads[run[0]]) & (other.u >= lo) & (other.u <= hi)
        return covered

    def overlap(self, train: "_Footprint") -> float:
        """The share of this route's samples on stretches of road that ``train`` drives, in [0, 1]."""
        return float(train.covers(self).mean()) if len(self.roads) else 0.0


def _footprint(graph, path) -> _Footprint:
    """The footprint of a ``LanePath``: each sample goes to the nearest lane of the path's own chain."""
    nodes = graph.graph.nodes
    n = max(int(math.ceil(path.length / OVERLAP_STEP)), 1)
    s = (np.arange(n) + 0.5) * (path.length / n)
    pts = np.asarray(path.polyline.point_at(s), dtype=np.float64).reshape(n, 2)
    chain = list(dict.fromkeys(path.lanes))
    dist = np.empty((len(chain), n))
    along = np.empty((len(chain), n))
    for k, lane in enumerate(chain):
        poly = graph.polyline(lane)
        a, ab = poly.points[:-1], np.diff(poly.points, axis=0)
        len2 = np.einsum("ij,ij->i", ab, ab)
        t = np.clip(np.einsum("nmj,mj->nm", pts[:, None, :] - a[None], ab) / len2, 0.0, 1.0)
        d = np.hypot(*(pts[:, None, :] - (a[None] + ab[None] * t[..., None])).transpose(2, 0, 1))
        m = np.argmin(d, axis=1)
        dist[k] = d[np.arange(n), m]
        along[k] = (poly.s[m] + t[np.arange(n), m] * np.sqrt(len2[m])) / poly.length
    best = np.argmin(dist, axis=0)
    lanes = np.asarray(chain)[best]
    lane_len = np.array([nodes[int(i)]["length"] for i in lanes])
    return _Footprint(nodes[path.lanes[0]]["edge"], nodes[path.lanes[-1]]["edge"], float(path.length),
                      np.array([nodes[int(i)]["edge"] for i in lanes]), along[best, np.arange(n)],
                      OVERLAP_STEP / np.maximum(lane_len, OVERLAP_STEP))


def _leaks(test: _Footprint, train: _Footprint, max_overlap: float) -> list[str]:
    """How ``test`` fails to be held out from ``train``, each as a phrase (none: it is held out)."""
    out = []
    if test.start_road == train.start_road:
        out.append(f"starts on the same road ({test.start_road!r})")
    if test.goal_road == train.goal_road:
        out.append(f"ends on the same road ({test.goal_road!r})")
    share = test.overlap(train)
    if share > max_overlap:
        out.append(f"runs {share:.0%} of its {test.length:.0f} m on the training route's roads "
                   f"(at most {max_overlap:.0%})")
    return out


def _route_footprint(graph, route, name: str) -> _Footprint:
    try:
        path = graph.route(route.start, route.goal, start_heading=route.start_heading)
    except MapError as exc:
        raise MapError(graph.source, f"route {name}: {exc.reason}") from None
    return _footprint(graph, path)


def _names(routes, split: str) -> list[str]:
    return [str(getattr(r, "name", f"{split} route {k}")) for k, r in enumerate(routes)]


def route_leaks(graph, train_routes: Sequence, test_routes: Sequence,
                max_overlap: float = MAX_TEST_OVERLAP) -> list[str]:
    """What keeps the test routes from being held out from the training routes, in words (empty: nothing).

    The rule (the module's docstring says why): a test route starts on no road
    a training route starts on, ends on no road one ends on, and runs at most
    ``max_overlap`` of its length on the roads of any one training route (as
    :data:`MAX_TEST_OVERLAP` measures it). Routes are anything with ``start``,
    ``goal`` and ``start_heading`` (a scene's :class:`sim2d.scene.Route`, a
    :class:`RouteChoice`); a ``name`` names them in the problems.

    Returns:
        One line per (test route, training route) pair that breaks the rule,
        e.g. ``test-0 against train-1: starts on the same road ('-4')``.

    Raises:
        MapError: a route that cannot be driven on ``graph`` (the message names it).
        ValueError: ``max_overlap`` outside [0, 1].
    """
    if not 0.0 <= max_overlap <= 1.0:
        raise ValueError(f"max_overlap must lie in [0, 1], not {max_overlap}")
    train = [_route_footprint(graph, r, n) for r, n in zip(train_routes, _names(train_routes, "train"))]
    out = []
    for route, name in zip(test_routes, _names(test_routes, "test")):
        test = _route_footprint(graph, route, name)
        for fp, train_name in zip(train, _names(train_routes, "train")):
            problems = _leaks(test, fp, max_overlap)
            if problems:
                out.append(f"{name} against {train_name}: {'; '.join(problems)}")
    return out


def held_out_impossible(graph, train_routes: Sequence) -> str | None:
    """Why no route on ``graph`` can be held out from ``train_routes``, whatever it is; None where one may be.

    A held-out route needs a road to start on where no training route starts,
    and one to end on where none ends. Where every road of the network
    (junction lanes aside) is some training route's start road, or every one
    some training route's goal road, there is none: a single one-way road is
    such a network, whatever its training route.

    Raises:
        MapError: a training route that cannot be driven on ``graph``.
    """
    nodes = graph.graph.nodes
    roads = sorted({nodes[i]["edge"] for i in range(graph.num_lanes) if not nodes[i]["is_junction"]})
    names = _names(train_routes, "train")
    feet = [_route_footprint(graph, r, n) for r, n in zip(train_routes, names)]
    for end, what in (("start_road", "starts"), ("goal_road", "ends")):
        taken = {getattr(fp, end) for fp in feet}
        if roads and set(roads) <= taken:
            return (f"every road of the network ({', '.join(repr(r) for r in roads)}) is where a training route "
                    f"{what}, so a held-out route cannot {what[:-1]} anywhere else")
    return None


def choose_split(graph, num_routes: int, test_share: float, min_length: float = MIN_ROUTE_LENGTH, seed: int = 0,
                 max_overlap: float = MAX_TEST_OVERLAP) -> tuple[list[SceneRoute], list[str]]:
    """Spread-out training and held-out routes, the held-out ones held out by the rule of :func:`route_leaks`.

    The routes are picked one at a time as :func:`choose_routes` picks them,
    train and test interleaved as :func:`split_routes` names them, except
    that each is picked among the drives that keep to the rule with the
    routes of the other split already chosen. A split that no drive can
    extend gets no more routes, so a map short of such drives gets fewer
    routes than asked, never leaky ones.

    Args:
        num_routes: routes asked for; ``num_test(num_routes, test_share)`` of them held out.
        test_share: share held out, in [0, 1].
        min_length: the shortest route [m].
        seed: route ``k``'s crowd seed is ``seed + k``.
        max_overlap: see :data:`MAX_TEST_OVERLAP`.

    Returns:
        The routes in file order, and one line per split that got fewer
        routes than asked, saying how many and why (empty where none did;
        the lines do not name the map).

    Raises:
        MapError: ``num_routes`` below 1, or no entry-to-exit drive of at
            least ``min_length`` metres.
        ValueError: a test share or ``max_overlap`` outside [0, 1].
    """
    if num_routes < 1:
        raise MapError(graph.source, f"the number of routes must be at least 1, not {num_routes}")
    num_test(1, test_share)
    if not 0.0 <= max_overlap <= 1.0:
        raise ValueError(f"max_overlap must lie in [0, 1], not {max_overlap}")
    options, paths = _options(graph, min_length)
    nodes = graph.graph.nodes
    ends = {r: (nodes[paths[r].lanes[0]]["edge"], nodes[paths[r].lanes[-1]]["edge"]) for r in options}
    feet: dict[RouteChoice, _Footprint] = {}
    overlaps: dict[tuple[RouteChoice, RouteChoice], float] = {}

    def foot(r: RouteChoice) -> _Footprint:
        if r not in feet:
            feet[r] = _footprint(graph, paths[r])
        return feet[r]

    def held_out(test: RouteChoice, train: RouteChoice) -> bool:
        # The rule of route_leaks, the cheap tests first.
        if ends[test][0] == ends[train][0] or ends[test][1] == ends[train][1]:
            return False
        if (test, train) not in overlaps:
            overlaps[test, train] = foot(test).overlap(foot(train))
        return overlaps[test, train] <= max_overlap

    slots = [_slot(k, test_share) for k in range(num_routes)]
    chosen: list[tuple[RouteChoice, str]] = []
    for k, split in enumerate(slots):
        taken = [r for r, _ in chosen]
        trains = [r for r, s in chosen if s == "train"]
        tests = [r for r, s in chosen if s == "test"]
        if split == "test":
            ok = [r for r in options if r not in taken and all(held_out(r, t) for t in trains)]
        else:
            ok = [r for r in options if r not in taken and all(held_out(t, r) for t in tests)]
        if not ok:
            continue
        if not taken:
            chosen.append((ok[0], split))
            continue
        # A drive between roads not yet paired in the scene while there is one (lanes side
        # by side make near twins), then any.
        pairs = {ends[r] for r in taken}
        ok = [r for r in ok if ends[r] not in pairs] or ok
        if split == "train" and "test" in slots[k + 1:]:
            # Leave the most drives (road pairs) free to hold out, then spread out.
            free = [t for t in options if t not in taken and all(held_out(t, r) for r in trains)]

            def score(r):
                return len({ends[t] for t in free if t != r and held_out(t, r)}), _spread(r, taken)
        else:
            def score(r):
                return _spread(r, taken)
        chosen.append((max(ok, key=score), split))
    asked = {split: slots.count(split) for split in ("train", "test")}

    def leak(test: RouteChoice, train: RouteChoice) -> list[str]:
        return _leaks(foot(test), foot(train), max_overlap)

    notes = []
    for split in ("test", "train"):
        got = sum(s == split for _, s in chosen)
        if got < asked[split]:
            notes.append(_shortfall(options, chosen, split, asked[split], min_length, max_overlap, leak))
    return _named(chosen, seed), notes


def _shortfall(options, chosen, split: str, asked: int, min_length: float, max_overlap: float, leak) -> str:
    """Why ``split`` got fewer than ``asked`` routes, in words."""
    got = sum(s == split for _, s in chosen)
    what = {"test": "held-out", "train": "training"}[split]
    head = f"{got} {what} route{'s' if got != 1 else ''} written, not the {asked} asked"
    taken = {r for r, _ in chosen}
    rest = [r for r in options if r not in taken]
    drives = (f"{len(options)} drive{'s' if len(options) != 1 else ''} of at least {min_length:g} m "
              "from entry to exit lanes")
    if not rest:
        return f"{head}: the network has only {drives}, and all are in the scene"
    others = [r for r, s in chosen if s != split]
    counts = {"starts": 0, "ends": 0, "runs": 0}
    for r in rest:
        problems = [p for o in others for p in (leak(r, o) if split == "test" else leak(o, r))]
        for key in counts:
            counts[key] += any(p.startswith(key) for p in problems)
    if split == "test":
        why = (f"starts on a road a training route starts on ({counts['starts']}), ends on a road one ends on "
               f"({counts['ends']}), or runs more than {max_overlap:.0%} of its length on one's roads "
               f"({counts['runs']}), and a held-out route may do none of these")
    else:
        why = (f"starts on a road a held-out route starts on ({counts['starts']}), ends on a road one ends on "
               f"({counts['ends']}), or has more than {max_overlap:.0%} of one's length on its roads "
               f"({counts['runs']}), and a training route may do none of these")
    return (f"{head}: each of the other {len(rest)} of the {drives} {why}; fewer routes are written rather than "
            f"leaky ones (ask for fewer routes, or export a larger area)")


def scene_text(name: str, network: str, lefthand: bool, routes: Sequence[SceneRoute],
               crowd: Mapping[str, object], header: str, notes: Sequence[str] = (), *,
               osm: str | None = None, lengths: bool = True) -> str:
    """A scene file's TOML text (see :mod:`sim2d.scene`).

    Args:
        name: the scene's name.
        network: the network file, relative to the scene file.
        lefthand: True for left-hand traffic.
        routes: the routes, in file order.
        crowd: the scene's crowd settings (name -> number).
        header: the first line's comment, without the ``#``.
        notes: more comment lines after it (why a scene has fewer routes than asked).
        osm: the OpenStreetMap file the network was imported from, relative to the scene file, or none.
        lengths: a comment after each route with its length [m].
    """
    lines = [f"# {header}", *(f"# {note}" for note in notes), f'name = "{name}"', f'network = "{network}"',
             *([f'osm = "{osm}"'] if osm else []), f'traffic = "{"left" if lefthand else "right"}"', "", "[crowd]"]
    lines += [f"{k} = {v}" for k, v in crowd.items()]
    for r in routes:
        c = r.route
        lines += ["", *([f"# {r.note}"] if r.note else []), "[[routes]]", f'name = "{r.name}"',
                  f'split = "{r.split}"', f"start = [{c.start[0]:.2f}, {c.start[1]:.2f}]",
                  f"goal = [{c.goal[0]:.2f}, {c.goal[1]:.2f}]", f"start_heading = {c.start_heading:.4f}",
                  f"seed = {r.seed}", *([f"# {c.length:.0f} m"] if lengths else [])]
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
        num_routes: routes to choose (fewer where the map has fewer drives, or
            fewer that keep to the held-out rule: :func:`choose_split`).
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


def write_scene(network: str | os.PathLike, output: str | os.PathLike, spec: SceneSpec = SceneSpec(),
                report: Callable[[str], None] | None = None) -> Path:
    """Choose routes on ``network`` (:func:`choose_split`) and write the scene file ``output`` (named by its stem).

    The traffic side is the network's; the network is named relative to the
    scene file, so the two can move together. Where a split gets fewer routes
    than asked, the file's header says why, and so does ``report`` (called
    with each such line) where given.

    Raises:
        MapError: an unreadable network, or none of the routes asked for.
    """
    from sim2d.lane_graph import load_lane_graph

    network, output = Path(network), Path(output)
    if output.suffix != ".toml":
        raise MapError(output, "a scene file's name must end in .toml")
    graph = load_lane_graph(network)
    routes, notes = choose_split(graph, spec.num_routes, spec.test_share, spec.min_length, spec.seed)
    rel = os.path.relpath(network.resolve(), output.resolve().parent).replace(os.sep, "/")
    header = (f"Generated by leader maps scene from {network.name}: {len(routes)} routes, "
              f"test share {spec.test_share:g}, seed {spec.seed}.")
    write_text(output, scene_text(output.stem, rel, graph.lefthand, routes, spec.crowd(), header, notes))
    for note in notes if report is not None else ():
        report(note)
    return output
