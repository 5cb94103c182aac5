"""Lane graphs read from SUMO networks.

A :class:`LaneGraph` is a ``networkx.DiGraph`` with one node per lane (junction
lanes included) and edges of three kinds: ``next`` (drive on, through junction
lanes), ``left`` and ``right`` (change to the adjacent lane of the same road
edge). It answers the map questions of the simulator and the planner in lane
coordinates, and compiles itself into flat arrays (:class:`LaneArrays`) for
numba kernels. networkx and shapely stay in this module.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import networkx as nx
import numpy as np

from sim2d.errors import MapError
from sim2d.polyline import Polyline, dedupe

NEXT, LEFT, RIGHT = "next", "left", "right"


@dataclass(frozen=True, eq=False)
class LaneArrays:
    """A lane graph as flat arrays, for kernels. L lanes, P points, E links.

    Attributes:
        points: (P, 2) centreline vertices of all lanes, lane after lane [m].
        arc: (P,) arc length of each vertex from its lane's start [m].
        lane_start: (L + 1,) lane i owns points[lane_start[i]:lane_start[i+1]].
        length: (L,) lane length [m].
        width: (L,) lane width [m].
        speed: (L,) speed limit [m/s].
        is_junction: (L,) True for junction (internal) lanes.
        succ_start: (L + 1,) CSR offsets into ``succ``.
        succ: (E,) successor lanes (``next`` edges) of lane i are
            succ[succ_start[i]:succ_start[i+1]].
        left: (L,) lane to the left, -1 if none.
        right: (L,) lane to the right, -1 if none.
    """

    points: np.ndarray
    arc: np.ndarray
    lane_start: np.ndarray
    length: np.ndarray
    width: np.ndarray
    speed: np.ndarray
    is_junction: np.ndarray
    succ_start: np.ndarray
    succ: np.ndarray
    left: np.ndarray
    right: np.ndarray

    @property
    def num_lanes(self) -> int:
        return len(self.length)


@dataclass(frozen=True)
class LanePose:
    """A pose in lane coordinates.

    Attributes:
        lane: lane index.
        s: distance along the lane's centreline [m].
        d: signed offset from the centreline [m], positive to the left.
        dist: distance of the point to the centreline [m] (= |d| inside the lane).
    """

    lane: int
    s: float
    d: float
    dist: float


@dataclass(frozen=True, eq=False)
class LanePath:
    """A path through the lane graph.

    Attributes:
        lanes: lane indices in driving order.
        s_start: where on ``lanes[0]`` the path starts [m].
        polyline: the path's geometry, from its start.
        kind: ``keep`` (follow ``next`` edges), ``left`` or ``right`` (change
            lane first), or ``route``.
    """

    lanes: tuple[int, ...]
    s_start: float
    polyline: Polyline
    kind: str = "keep"

    @property
    def length(self) -> float:
        return self.polyline.length


def _read_lefthand(path: Path) -> bool:
    # The <net> element says lefthand="true"; older files only say so in the
    # configuration header netconvert wrote.
    with open(path, "rb") as f:
        head = f.read(16384).decode("utf-8", errors="replace")
    m = re.search(r"<net\b[^>]*>", head)
    if m and re.search(r'lefthand="(true|1)"', m.group(0)):
        return True
    return bool(re.search(r'<lefthand\s+value="(true|1)"', head))


def _read_sumo(path: Path):
    import sumolib  # light, but only map code needs it

    try:
        return sumolib.net.readNet(str(path), withInternal=True)
    except Exception as exc:  # sumolib raises whatever its SAX parser raises
        raise MapError(path, f"cannot be read as a SUMO network: {exc}") from None


def load_lane_graph(path: str | os.PathLike, *, lefthand: bool | None = None) -> "LaneGraph":
    """Read a SUMO ``.net.xml`` into a :class:`LaneGraph`.

    Args:
        path: the network file (written by netconvert, possibly edited by hand).
        lefthand: traffic side; read from the file when None.

    Raises:
        MapError: missing file, not a SUMO network, or no drivable lane.
    """
    path = Path(path)
    if not path.is_file():
        raise MapError(path, "no such file")
    with open(path, "rb") as f:
        head = f.read(4096)
    if b"<net" not in head and b"<?xml" not in head[:100]:
        raise MapError(path, "not a SUMO network (no <net> element)")
    net = _read_sumo(path)
    if lefthand is None:
        lefthand = _read_lefthand(path)
    return LaneGraph._from_sumo(net, path, lefthand)


class LaneGraph:
    """Lanes of a road network as a directed graph, with lane-coordinate queries.

    Nodes are lane indices ``0 .. num_lanes - 1`` with attributes ``id`` (SUMO
    lane id), ``edge`` (SUMO edge id), ``index`` (lane index on its edge),
    ``polyline`` (:class:`Polyline` centreline), ``width`` [m], ``length`` [m],
    ``speed`` [m/s], ``is_junction``. Edges carry ``kind`` in
    ``{"next", "left", "right"}``.
    """

    def __init__(self, graph: nx.DiGraph, *, lefthand: bool, source: str = "<memory>"):
        if graph.number_of_nodes() == 0:
            raise MapError(source, "the network has no drivable lanes")
        if sorted(graph.nodes) != list(range(graph.number_of_nodes())):
            raise ValueError("lane graph nodes must be 0 .. n-1")
        self.graph = graph
        self.lefthand = lefthand
        self.source = source
        self.lane_ids: tuple[str, ...] = tuple(graph.nodes[i]["id"] for i in range(len(graph)))

    # ------------------------------------------------------------------ build
    @classmethod
    def _from_sumo(cls, net, path: Path, lefthand: bool) -> "LaneGraph":
        lanes = []
        for edge in net.getEdges(withInternal=True):
            if edge.getFunction() in ("walkingarea", "crossing"):
                continue
            for lane in edge.getLanes():
                if lane.allows("passenger"):
                    lanes.append(lane)
        g = nx.DiGraph()
        index = {}
        degenerate = set()
        for lane in lanes:
            pts = dedupe(np.asarray(lane.getShape(), dtype=np.float64))
            i = len(index)
            index[lane.getID()] = i
            attrs = dict(
                id=lane.getID(), edge=lane.getEdge().getID(), index=lane.getIndex(),
                width=float(lane.getWidth()), speed=float(lane.getSpeed()),
                is_junction=lane.getEdge().getFunction() == "internal",
            )
            if len(pts) < 2:
                degenerate.add(i)
                attrs.update(polyline=None, length=0.0)
            else:
                poly = Polyline.from_points(pts)
                attrs.update(polyline=poly, length=poly.length)
            g.add_node(i, **attrs)
        if not index:
            raise MapError(path, "the network has no drivable lanes")
        for lane in lanes:
            i = index[lane.getID()]
            for conn in lane.getOutgoing():
                via = conn.getViaLaneID()
                j = index.get(via) if via else None
                if j is None:
                    j = index.get(conn.getToLane().getID())
                if j is not None and j != i:
                    g.add_edge(i, j, kind=NEXT)
        # Zero-length junction lanes: route their traffic around them.
        for i in degenerate:
            for p in list(g.predecessors(i)):
                for n in list(g.successors(i)):
                    if g.edges[p, i]["kind"] == NEXT and g.edges[i, n]["kind"] == NEXT and p != n:
                        g.add_edge(p, n, kind=NEXT)
            g.remove_node(i)
        g = nx.convert_node_labels_to_integers(g, ordering="sorted")
        by_edge: dict[str, list[int]] = {}
        for i, a in g.nodes(data=True):
            by_edge.setdefault(a["edge"], []).append(i)
        for members in by_edge.values():
            members.sort(key=lambda i: g.nodes[i]["index"])
            for lo, hi in zip(members, members[1:]):
                if g.nodes[hi]["index"] != g.nodes[lo]["index"] + 1:
                    continue
                # Lane index 0 is the kerb lane: rightmost in right-hand traffic,
                # leftmost in left-hand traffic.
                if lefthand:
                    g.add_edge(lo, hi, kind=RIGHT)
                    g.add_edge(hi, lo, kind=LEFT)
                else:
                    g.add_edge(lo, hi, kind=LEFT)
                    g.add_edge(hi, lo, kind=RIGHT)
        return cls(g, lefthand=lefthand, source=str(path))

    # ------------------------------------------------------------------ basics
    @property
    def num_lanes(self) -> int:
        return self.graph.number_of_nodes()

    def polyline(self, lane: int) -> Polyline:
        return self.graph.nodes[lane]["polyline"]

    def successors(self, lane: int) -> list[int]:
        """Lanes reached by driving on (``next`` edges), in index order."""
        return sorted(j for j in self.graph.successors(lane) if self.graph.edges[lane, j]["kind"] == NEXT)

    def predecessors(self, lane: int) -> list[int]:
        return sorted(j for j in self.graph.predecessors(lane) if self.graph.edges[j, lane]["kind"] == NEXT)

    def neighbour(self, lane: int, side: str) -> int | None:
        """The adjacent lane on ``side`` (``"left"`` or ``"right"``), or None."""
        for j in self.graph.successors(lane):
            if self.graph.edges[lane, j]["kind"] == side:
                return j
        return None

    @cached_property
    def next_graph(self) -> nx.DiGraph:
        """The subgraph of ``next`` edges only, weighted by the length of the lane left."""
        h = nx.DiGraph()
        h.add_nodes_from(self.graph.nodes)
        for i, j, k in self.graph.edges(data="kind"):
            if k == NEXT:
                h.add_edge(i, j, weight=self.graph.nodes[i]["length"])
        return h

    def route_graph(self, change_cost: float) -> nx.DiGraph:
        """``next`` edges weighted by lane length, and lane changes costing ``change_cost`` [m]."""
        h = self.next_graph.copy()
        for i, j, k in self.graph.edges(data="kind"):
            if k in (LEFT, RIGHT):
                h.add_edge(i, j, weight=change_cost)
        return h

    def main_component(self) -> set[int]:
        """The largest set of lanes that all reach each other by driving on."""
        return max(nx.strongly_connected_components(self.next_graph), key=len)

    @cached_property
    def arrays(self) -> LaneArrays:
        """The graph compiled into flat arrays for kernels (built once)."""
        n = self.num_lanes
        polys = [self.polyline(i) for i in range(n)]
        lane_start = np.zeros(n + 1, dtype=np.int64)
        lane_start[1:] = np.cumsum([len(p.points) for p in polys])
        succ_lists = [self.successors(i) for i in range(n)]
        succ_start = np.zeros(n + 1, dtype=np.int64)
        succ_start[1:] = np.cumsum([len(s) for s in succ_lists])
        nodes = self.graph.nodes
        arrays = LaneArrays(
            points=np.concatenate([p.points for p in polys]),
            arc=np.concatenate([p.s for p in polys]),
            lane_start=lane_start,
            length=np.array([nodes[i]["length"] for i in range(n)], dtype=np.float64),
            width=np.array([nodes[i]["width"] for i in range(n)], dtype=np.float64),
            speed=np.array([nodes[i]["speed"] for i in range(n)], dtype=np.float64),
            is_junction=np.array([nodes[i]["is_junction"] for i in range(n)], dtype=np.bool_),
            succ_start=succ_start,
            succ=np.array([j for s in succ_lists for j in s], dtype=np.int64),
            left=np.array([-1 if (j := self.neighbour(i, LEFT)) is None else j for i in range(n)], dtype=np.int64),
            right=np.array([-1 if (j := self.neighbour(i, RIGHT)) is None else j for i in range(n)], dtype=np.int64),
        )
        for a in vars(arrays).values():
            a.setflags(write=False)
        return arrays

    @cached_property
    def _segments(self):
        arr = self.arrays
        owner = np.repeat(np.arange(self.num_lanes), np.diff(arr.lane_start))
        last = np.zeros(len(arr.points), dtype=bool)
        last[arr.lane_start[1:] - 1] = True
        a_idx = np.flatnonzero(~last)
        a, b = arr.points[a_idx], arr.points[a_idx + 1]
        ab = b - a
        return a, ab, np.einsum("ij,ij->i", ab, ab), owner[a_idx], arr.arc[a_idx], np.arctan2(ab[:, 1], ab[:, 0])

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of all lane centrelines [m]."""
        p = self.arrays.points
        return float(p[:, 0].min()), float(p[:, 1].min()), float(p[:, 0].max()), float(p[:, 1].max())

    # ------------------------------------------------------------------ queries
    def locate(self, xy, heading: float | None = None, *, max_dist: float = 10.0,
               heading_tol: float = math.pi / 2) -> LanePose:
        """The lane a pose is on.

        Args:
            xy: (2,) position [m].
            heading: direction of travel [rad]; if given, only lanes whose
                direction is within ``heading_tol`` of it count (so a car on a
                two-way road is put on its own carriageway).
            max_dist: farthest a centreline may be [m].

        Raises:
            MapError: no lane within ``max_dist`` (with a matching direction).
        """
        xy = np.asarray(xy, dtype=np.float64).reshape(2)
        if not np.all(np.isfinite(xy)):
            raise MapError(self.source, f"cannot locate a non-finite point {xy.tolist()}")
        a, ab, len2, owner, arc0, seg_heading = self._segments
        t = np.clip(np.einsum("ij,ij->i", xy - a, ab) / len2, 0.0, 1.0)
        foot = a + ab * t[:, None]
        dist = np.hypot(foot[:, 0] - xy[0], foot[:, 1] - xy[1])
        if heading is not None:
            dh = np.abs((seg_heading - heading + np.pi) % (2 * np.pi) - np.pi)
            dist = np.where(dh <= heading_tol, dist, np.inf)
            # Among overlapping lanes (junctions) prefer the one that points our way.
            score = dist + 0.5 * dh
        else:
            score = dist
        k = int(np.argmin(score))
        if not dist[k] <= max_dist:
            what = "" if heading is None else f" heading {math.degrees(heading):.0f} deg"
            raise MapError(self.source, f"no lane within {max_dist:g} m of ({xy[0]:.1f}, {xy[1]:.1f}){what}")
        cross = ab[k, 0] * (xy[1] - a[k, 1]) - ab[k, 1] * (xy[0] - a[k, 0])
        return LanePose(int(owner[k]), float(arc0[k] + t[k] * np.sqrt(len2[k])),
                        float(np.copysign(dist[k], cross)), float(dist[k]))

    def path_points(self, lanes, s_start: float = 0.0, length: float | None = None,
                    lead_in: np.ndarray | None = None, change_length: float = 12.0) -> Polyline:
        """Geometry of a chain of lanes, from ``s_start`` on the first.

        Args:
            lanes: lane indices; each is a successor (``next``) of the one
                before, or its neighbour (``left`` / ``right``): a lane change,
                made over ``change_length`` from where the path is on the lane.
            s_start: start on ``lanes[0]`` [m].
            length: cut the path after this length [m] (None: whole chain).
            lead_in: optional (2,) point the path starts from (a lane change).
            change_length: distance over which a lane change is made [m].
        """
        parts = []
        if lead_in is not None:
            parts.append(np.asarray(lead_in, dtype=np.float64).reshape(1, 2))
        s_on = float(s_start)  # where the path enters the current lane
        for k, lane in enumerate(lanes):
            poly = self.polyline(lane)
            if k > 0 and self.graph.edges[lanes[k - 1], lane]["kind"] != NEXT:
                prev_len = self.graph.nodes[lanes[k - 1]]["length"]
                s_on = s_on * poly.length / max(prev_len, 1e-6) + change_length
                if parts:
                    # the change starts where the path is on the previous lane
                    parts[-1] = parts[-1][self._upto(lanes[k - 1], parts[-1], s_on - change_length)]
            elif k > 0:
                s_on = 0.0
            if s_on > 0.0:
                s0 = min(s_on, poly.length - 1e-6)
                parts.append(np.vstack([poly.point_at(s0)[None], poly.points[poly.s > s0]]))
            else:
                parts.append(poly.points)
        line = Polyline.from_points(np.concatenate(parts))
        if length is not None and length < line.length:
            line = line.slice(0.0, length)
        return line

    def _upto(self, lane: int, pts: np.ndarray, s_cut: float) -> np.ndarray:
        # Rows of ``pts`` (a piece of ``lane``) that lie before arc length s_cut on it.
        poly = self.polyline(lane)
        keep = np.array([poly.project(p)[0] <= s_cut + 1e-9 for p in pts])
        keep[0] = True
        return keep

    def candidate_paths(self, lane: int, s: float, *, length: float = 50.0,
                        lane_changes: bool = True, change_length: float = 12.0,
                        max_paths: int = 8) -> list[LanePath]:
        """The branches of the lane graph ahead of a point: an agent's possible intentions.

        Follows ``next`` edges until each branch is ``length`` long (or ends),
        and, where the lane has neighbours on its road edge, adds a path that
        changes to each within ``change_length``.

        Args:
            lane: the lane the agent is on.
            s: where on it [m].
            length: how far each path reaches [m] (40-60 m covers a 12-step
                search horizon plus rollout at urban speeds).
            lane_changes: also return lane-change paths.
            change_length: distance over which a lane change is made [m].
            max_paths: at most this many paths, lane keeping first.

        Returns:
            Paths in a fixed order: keeping lane (branches in successor order),
            then change left, then change right.
        """
        if not 0 <= lane < self.num_lanes:
            raise MapError(self.source, f"lane index {lane} out of range 0..{self.num_lanes - 1}")
        out = [LanePath(tuple(ch), s, self.path_points(ch, s, length), "keep")
               for ch in self._branches(lane, s, length, max_paths)]
        if lane_changes and not self.graph.nodes[lane]["is_junction"]:
            here = self.polyline(lane).point_at(s)
            for side in (LEFT, RIGHT):
                nb = self.neighbour(lane, side)
                if nb is None or len(out) >= max_paths:
                    continue
                nb_len = self.graph.nodes[nb]["length"]
                s_nb = s * nb_len / max(self.graph.nodes[lane]["length"], 1e-6) + change_length
                if s_nb >= nb_len:
                    continue
                for ch in self._branches(nb, s_nb, length - change_length, 1):
                    out.append(LanePath(tuple(ch), s_nb, self.path_points(ch, s_nb, length, lead_in=here), side))
        return out[:max_paths]

    def _branches(self, lane: int, s: float, length: float, max_paths: int) -> list[list[int]]:
        # Depth-first over next edges; a branch ends when long enough, at a dead
        # end, or where it would loop back onto itself.
        done: list[list[int]] = []
        stack = [([lane], self.graph.nodes[lane]["length"] - s)]
        while stack and len(done) < max_paths:
            chain, reach = stack.pop()
            succ = [j for j in self.successors(chain[-1]) if j not in chain]
            if reach >= length or not succ:
                done.append(chain)
                continue
            for j in reversed(succ):
                stack.append((chain + [j], reach + self.graph.nodes[j]["length"]))
        return done

    def route(self, start_xy, goal_xy, *, start_heading: float | None = None,
              goal_heading: float | None = None, change_length: float = 12.0,
              change_penalty: float = 20.0) -> LanePath:
        """The shortest drive (by length) from one point to another, as a path.

        Drives on through junction lanes and changes lanes where it must (a
        lane change costs ``change_penalty`` metres, so the route changes only
        where that pays). Starts on the lane at ``start_xy`` and ends on the
        lane at ``goal_xy``, or, where that lane cannot be reached, on a
        parallel lane of the same road edge.

        Raises:
            MapError: a point far from any lane, or no drive between them.
        """
        p0 = self.locate(start_xy, start_heading)
        p1 = self.locate(goal_xy, goal_heading)
        g = self.route_graph(change_penalty)
        dist, paths = nx.single_source_dijkstra(g, p0.lane, weight="weight")
        goals = [b for b in self._parallel(p1.lane) if b in dist]
        if not goals:
            raise MapError(self.source, f"no drive from lane {self.lane_ids[p0.lane]} to lane "
                           f"{self.lane_ids[p1.lane]}: the goal is not reachable from the start")
        chain = paths[p1.lane if p1.lane in dist else min(goals, key=lambda b: dist[b])]
        s1 = self._scaled_s(p1, chain[-1])
        if len(chain) == 1:
            if s1 <= p0.s:
                raise MapError(self.source, "the goal lies behind the start on the same lane")
            return LanePath(tuple(chain), p0.s, self.path_points(chain, p0.s, s1 - p0.s,
                                                                 change_length=change_length), "route")
        line = self.path_points(chain, p0.s, change_length=change_length)
        tail = self.graph.nodes[chain[-1]]["length"] - s1
        return LanePath(tuple(chain), p0.s, line.slice(0.0, max(line.length - tail, 1.0)), "route")

    def _parallel(self, lane: int) -> list[int]:
        edge = self.graph.nodes[lane]["edge"]
        return sorted(i for i, a in self.graph.nodes(data=True) if a["edge"] == edge)

    def _scaled_s(self, pose: LanePose, lane: int) -> float:
        if lane == pose.lane:
            return pose.s
        return self.polyline(lane).project(self.polyline(pose.lane).point_at(pose.s))[0]

    # ------------------------------------------------------------------ surfaces
    @cached_property
    def road_polygon(self):
        """The drivable surface: the union of all lanes (a shapely geometry)."""
        import shapely
        from shapely.geometry import LineString

        lines = [LineString(self.polyline(i).points).buffer(self.graph.nodes[i]["width"] / 2.0, cap_style="flat")
                 for i in range(self.num_lanes)]
        return shapely.union_all(lines).buffer(0.05).buffer(-0.05)

    def sidewalks(self, offset: float = 1.5, min_length: float = 20.0) -> list[Polyline]:
        """Walkways beside the road: the road's outline pushed out by ``offset`` [m].

        Returns:
            Polylines at least ``min_length`` [m] long, in a fixed order.
        """
        from shapely.geometry import LineString, MultiLineString

        outline = self.road_polygon.buffer(offset, join_style="mitre").boundary
        pieces = outline.geoms if isinstance(outline, MultiLineString) else [outline]
        out = []
        for piece in pieces:
            if isinstance(piece, LineString) and piece.length >= min_length:
                out.append(Polyline.from_points(np.asarray(piece.coords)))
        out.sort(key=lambda p: (-p.length, float(p.points[0, 0]), float(p.points[0, 1])))
        return out

    def summary(self) -> dict:
        """Counts and extent, for ``leader maps info`` and the benchmarks."""
        comp = self.main_component()
        xmin, ymin, xmax, ymax = self.bounds
        num_junction = int(self.arrays.is_junction.sum())
        kinds = [k for _, _, k in self.graph.edges(data="kind")]
        return dict(
            source=self.source, lefthand=self.lefthand, lanes=self.num_lanes,
            junction_lanes=num_junction, road_lanes=self.num_lanes - num_junction,
            connections=kinds.count(NEXT), lane_changes=kinds.count(LEFT) + kinds.count(RIGHT),
            main_component=len(comp), total_length_m=round(float(self.arrays.length.sum()), 1),
            extent_m=[round(xmax - xmin, 1), round(ymax - ymin, 1)],
        )
