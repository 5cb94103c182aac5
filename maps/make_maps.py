"""Write the project's own maps: OpenStreetMap XML from geometric parameters,
converted with netconvert, plus one scene file per map.

For every map in :data:`MAPS` this module

1. lays out the roads in local metres (x east, y north) from the map's frozen
   parameter dataclass and writes ``NAME.osm`` (nodes projected to lat/lon
   around the map's own origin with an equirectangular approximation);
2. converts it with :func:`sim2d.osm_import.import_osm` to ``NAME.net.xml``
   (left- or right-hand traffic as the map says);
3. places the ego's reference routes on lane centrelines of the generated
   network and writes ``NAME.toml`` (format: :mod:`sim2d.scene`), then checks
   that every route can be driven and has the required length.

Everything is deterministic: running it again reproduces the same bytes.
netconvert stamps the time of the run into the comment at the top of the
network; that stamp is removed (see :func:`_strip_timestamp`).

Usage::

    python maps/make_maps.py                 # all maps into maps/
    python maps/make_maps.py -o /tmp/maps magic highway
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable
from xml.sax.saxutils import quoteattr

import numpy as np

if __package__ in (None, ""):  # run as a script from a checkout
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sim2d.lane_graph import LaneGraph, load_lane_graph  # noqa: E402
from sim2d.osm_import import import_osm  # noqa: E402
from sim2d import scene_writer  # noqa: E402
from sim2d.scene import load_scene  # noqa: E402

MAPS_DIR = Path(__file__).resolve().parent
EARTH_RADIUS_M = 6_371_008.8  # mean Earth radius [m]
GENERATOR = "leader-py maps/make_maps.py"
SCENE_NOTE = "Written by maps/make_maps.py: change the parameters there and regenerate."

Point = tuple[float, float]


# --------------------------------------------------------------------------- OSM


@dataclass(frozen=True)
class Origin:
    """Where a map's local frame (0, 0) lies on Earth.

    Attributes:
        lat: latitude [deg].
        lon: longitude [deg].
    """

    lat: float
    lon: float

    def to_latlon(self, xy: Point) -> tuple[float, float]:
        """Local (x east, y north) [m] -> (lat, lon) [deg], equirectangular."""
        lat = self.lat + math.degrees(xy[1] / EARTH_RADIUS_M)
        lon = self.lon + math.degrees(xy[0] / (EARTH_RADIUS_M * math.cos(math.radians(self.lat))))
        return lat, lon


class OsmBuilder:
    """Nodes (in local metres) and ways, written as OSM XML 0.6.

    Node and way ids count up from 1 in the order they are added, so the same
    calls give the same file.
    """

    def __init__(self, origin: Origin):
        self.origin = origin
        self.nodes: dict[int, Point] = {}
        self.ways: list[tuple[int, tuple[int, ...], dict[str, str]]] = []

    def node(self, xy) -> int:
        """Add a node at local ``xy`` [m]; returns its id."""
        nid = len(self.nodes) + 1
        self.nodes[nid] = (float(xy[0]), float(xy[1]))
        return nid

    def nodes_at(self, points) -> list[int]:
        return [self.node(p) for p in points]

    def way(self, refs, tags: dict[str, object]) -> int:
        """Add a way through node ids ``refs`` with ``tags``; returns its id."""
        refs = tuple(int(r) for r in refs)
        if len(refs) < 2 or any(r not in self.nodes for r in refs):
            raise ValueError(f"a way needs two or more known nodes, not {refs}")
        wid = len(self.ways) + 1
        self.ways.append((wid, refs, {str(k): str(v) for k, v in tags.items()}))
        return wid

    def xml(self) -> str:
        """The map as OSM XML text."""
        ll = {nid: self.origin.to_latlon(xy) for nid, xy in self.nodes.items()}
        lats = [a for a, _ in ll.values()]
        lons = [b for _, b in ll.values()]
        out = ['<?xml version="1.0" encoding="UTF-8"?>',
               f'<osm version="0.6" generator={quoteattr(GENERATOR)}>',
               f' <bounds minlat="{min(lats):.8f}" minlon="{min(lons):.8f}" '
               f'maxlat="{max(lats):.8f}" maxlon="{max(lons):.8f}"/>']
        for nid, (lat, lon) in ll.items():
            out.append(f' <node id="{nid}" version="1" visible="true" lat="{lat:.8f}" lon="{lon:.8f}"/>')
        for wid, refs, tags in self.ways:
            out.append(f' <way id="{wid}" version="1" visible="true">')
            out.extend(f'  <nd ref="{r}"/>' for r in refs)
            out.extend(f'  <tag k={quoteattr(k)} v={quoteattr(v)}/>' for k, v in sorted(tags.items()))
            out.append(" </way>")
        out.append("</osm>")
        return "\n".join(out) + "\n"


# ------------------------------------------------------------------- geometry


def polar(centre: Point, radius: float, angle: float) -> Point:
    """The point ``radius`` [m] from ``centre`` in direction ``angle`` [rad]."""
    return centre[0] + radius * math.cos(angle), centre[1] + radius * math.sin(angle)


def add(p: Point, q: Point, scale: float = 1.0) -> Point:
    return p[0] + scale * q[0], p[1] + scale * q[1]


def unit(angle: float) -> Point:
    return math.cos(angle), math.sin(angle)


def bezier(p0: Point, p1: Point, p2: Point, p3: Point, num: int) -> list[Point]:
    """``num`` + 1 points of the cubic Bezier curve p0 -> p3, ends included."""
    out = []
    for k in range(num + 1):
        t = k / num
        a, b, c, d = (1 - t) ** 3, 3 * t * (1 - t) ** 2, 3 * t * t * (1 - t), t ** 3
        out.append((a * p0[0] + b * p1[0] + c * p2[0] + d * p3[0],
                    a * p0[1] + b * p1[1] + c * p2[1] + d * p3[1]))
    return out


def ring(osm: OsmBuilder, centre: Point, radius: float, attach: list[float], *, clockwise: bool,
         tags: dict[str, object], step_deg: float = 30.0) -> dict[float, int]:
    """A closed roundabout way through nodes at the ``attach`` angles [rad].

    Nodes are added between attachments so that no arc spans more than
    ``step_deg``; the way runs clockwise or anticlockwise (roundabouts turn
    clockwise in left-hand traffic, anticlockwise in right-hand traffic).

    Returns:
        The node id at each attachment angle.
    """
    two_pi = 2 * math.pi
    att = sorted({a % two_pi for a in attach})
    angles = []
    for k, a in enumerate(att):
        b = att[(k + 1) % len(att)] + (two_pi if k + 1 == len(att) else 0.0)
        n = max(1, math.ceil(math.degrees(b - a) / step_deg - 1e-9))
        angles.extend(a + (b - a) * j / n for j in range(n))
    ids = {a: osm.node(polar(centre, radius, a)) for a in angles}
    order = [ids[a] for a in (reversed(angles) if clockwise else angles)]
    osm.way(order + [order[0]], {**tags, "junction": "roundabout", "oneway": "yes"})
    return {a: ids[a % two_pi] for a in attach}


# --------------------------------------------------------------------- routes


@dataclass(frozen=True)
class Anchor:
    """A point of a route in the map's local frame, snapped later to a lane.

    Attributes:
        xy: near the lane [m], local frame (the OSM way's centre line is fine:
            the heading picks the carriageway).
        heading_deg: direction of travel there [deg], anticlockwise from east.
    """

    xy: Point
    heading_deg: float


@dataclass(frozen=True)
class RouteSpec:
    """An ego reference route: where it starts and ends, and what it shows."""

    name: str
    split: str
    start: Anchor
    goal: Anchor
    seed: int
    note: str


@dataclass(frozen=True)
class MapSpec:
    """A map: how to build it and what its scene file says.

    Attributes:
        name: file stem in ``maps/``.
        lefthand: left-hand traffic.
        build: lays out the roads; returns the OSM builder and the routes.
        crowd: (num_cars, num_bikes, num_pedestrians).
        description: first comment line of the scene file.
        min_route_m: shortest route path allowed [m] (0: no limit).
        max_route_m: longest route path allowed [m].
    """

    name: str
    lefthand: bool
    build: Callable[[], tuple[OsmBuilder, tuple[RouteSpec, ...]]]
    crowd: tuple[int, int, int]
    description: str
    min_route_m: float = 0.0
    max_route_m: float = 1e9


# ---------------------------------------------------------------------- magic


@dataclass(frozen=True)
class MagicParams:
    """Five mini roundabouts on a ring, joined by two-way roads; left-hand traffic.

    Attributes:
        origin: the centre of the ring (Swindon's Magic Roundabout).
        num_minis: mini roundabouts on the ring.
        ring_radius: from the centre to each mini roundabout's centre [m].
        mini_radius: radius of each mini roundabout [m].
        arm_length: how far each arm reaches beyond its mini roundabout [m].
        arm_lanes: lanes per direction on the arms.
        mini_lanes: lanes on each mini roundabout.
        link_lanes: lanes per direction on the roads between mini roundabouts.
        link_attach_deg: the links meet a mini roundabout this many degrees
            either side of its arm.
        link_handle: tangent length of the links' Bezier curves [m].
        first_angle_deg: direction of the first mini roundabout from the centre [deg].
        arm_speed_kmh, ring_speed_kmh: speed limits [km/h].
    """

    origin: Origin = Origin(51.562900, -1.771300)
    num_minis: int = 5
    ring_radius: float = 50.0
    mini_radius: float = 10.0
    arm_length: float = 150.0
    arm_lanes: int = 2
    mini_lanes: int = 1
    link_lanes: int = 1
    link_attach_deg: float = 120.0
    link_handle: float = 15.0
    first_angle_deg: float = 90.0
    arm_speed_kmh: int = 48
    ring_speed_kmh: int = 32


MAGIC = MagicParams()


def magic_angle(p: MagicParams, i: int) -> float:
    """Direction [rad] of mini roundabout ``i`` from the centre (they go anticlockwise)."""
    return math.radians(p.first_angle_deg) + 2 * math.pi * (i % p.num_minis) / p.num_minis


def magic_arm_point(p: MagicParams, i: int, dist: float) -> Point:
    """On arm ``i``'s centre line, ``dist`` [m] out from its mini roundabout's edge."""
    phi = magic_angle(p, i)
    return polar(polar((0.0, 0.0), p.ring_radius, phi), p.mini_radius + dist, phi)


def build_magic(p: MagicParams = MAGIC) -> tuple[OsmBuilder, tuple[RouteSpec, ...]]:
    osm = OsmBuilder(p.origin)
    n = p.num_minis
    # Arm and links meet each mini roundabout at three points spread evenly
    # round it, so that their junctions leave some of the ring between them;
    # the links leave radially and bend round onto the big ring.
    beta = math.radians(p.link_attach_deg)
    ends = []
    curves = {}  # the link from mini i to mini i + 1, as drawn
    for i in range(n):
        phi = magic_angle(p, i)
        centre = polar((0.0, 0.0), p.ring_radius, phi)
        att = ring(osm, centre, p.mini_radius, [phi, phi + beta, phi - beta], clockwise=True,
                   tags={"highway": "primary", "lanes": p.mini_lanes, "maxspeed": p.ring_speed_kmh,
                         "name": f"Mini roundabout {i}"})
        ends.append((att[phi + beta], att[phi - beta]))  # towards i+1, towards i-1
        # The ring has one lane: netconvert lets the arm's kerb lane in and
        # ends the offside lane at the give-way line (SUMO's lane drop), so
        # traffic there changes lanes before the mini roundabout.
        outer = osm.node(magic_arm_point(p, i, p.arm_length))
        osm.way([att[phi], outer], {
            "highway": "primary", "lanes": 2 * p.arm_lanes, "lanes:forward": p.arm_lanes,
            "lanes:backward": p.arm_lanes,
            "maxspeed": p.arm_speed_kmh, "name": f"Arm {i}"})
    for i in range(n):
        j = (i + 1) % n
        a0, a1 = magic_angle(p, i) + beta, magic_angle(p, j) - beta
        p0 = polar(polar((0.0, 0.0), p.ring_radius, magic_angle(p, i)), p.mini_radius, a0)
        p3 = polar(polar((0.0, 0.0), p.ring_radius, magic_angle(p, j)), p.mini_radius, a1)
        curve = bezier(p0, add(p0, unit(a0), p.link_handle), add(p3, unit(a1), p.link_handle), p3, 8)
        curves[i] = curve
        osm.way([ends[i][0], *osm.nodes_at(curve[1:-1]), ends[j][1]], {
            "highway": "primary", "lanes": 2 * p.link_lanes, "maxspeed": p.ring_speed_kmh,
            "name": f"Ring {i}-{j}"})

    def arm_in(i, dist=140.0):  # driving towards the mini roundabout
        return Anchor(magic_arm_point(p, i, dist), math.degrees(magic_angle(p, i)) + 180.0)

    def arm_out(i, dist=60.0):  # driving away from it
        return Anchor(magic_arm_point(p, i, dist), math.degrees(magic_angle(p, i)))

    def link(i, j, k=2):  # on the link from mini i to its neighbour j, at point k of its curve's 8 pieces
        pts = curves[i] if j == (i + 1) % n else curves[j][::-1]
        (x0, y0), (x1, y1) = pts[k], pts[k + 1]
        return Anchor(pts[k], math.degrees(math.atan2(y1 - y0, x1 - x0)))

    # Every arm in is a training route's start, and every arm out but arm 0's a
    # training route's goal: the held-out routes start on the links between the
    # mini roundabouts and leave by arm 0 (the rule of sim2d.scene_writer.route_leaks).

    routes = (
        RouteSpec("train-0", "train", arm_in(0), arm_out(1), 101, "arm 0 -> minis 0, 1 (outer ring) -> arm 1"),
        RouteSpec("train-1", "train", arm_in(1), arm_out(3), 102, "arm 1 -> across the minis -> arm 3"),
        RouteSpec("train-2", "train", arm_in(2), arm_out(1), 103, "arm 2 -> inner ring -> arm 1"),
        RouteSpec("train-3", "train", arm_in(3), arm_out(4), 104, "arm 3 -> minis 3, 4 -> arm 4"),
        RouteSpec("train-4", "train", arm_in(4), arm_out(2), 105, "arm 4 -> two links of the ring -> arm 2"),
        RouteSpec("test-0", "test", link(2, 1), arm_out(0, 80.0), 201, "link from mini 2 -> minis 1, 0 -> arm 0"),
        RouteSpec("test-1", "test", link(3, 2), arm_out(0, 80.0), 202, "link from mini 3 -> minis 2, 1, 0 -> arm 0"),
        RouteSpec("test-2", "test", link(0, 4), arm_out(0, 80.0), 203,
                  "link from mini 0 -> round mini 4 and back -> mini 0 -> arm 0"),
        RouteSpec("test-3", "test", link(2, 3), arm_out(0, 80.0), 204, "link from mini 2 -> minis 3, 4, 0 -> arm 0"),
        RouteSpec("test-4", "test", link(3, 4), arm_out(0, 80.0), 205, "link from mini 3 -> minis 4, 0 -> arm 0"),
    )
    return osm, routes


# --------------------------------------------------------------------- meskel


@dataclass(frozen=True)
class MeskelParams:
    """A big one-way loop with six dual-carriageway arms and right-turn slips;
    right-hand traffic.

    Attributes:
        origin: the centre of the square (Meskel Square, Addis Ababa).
        loop_radius: radius of the loop's centre line [m].
        loop_lanes: lanes on the loop.
        arm_lanes: lanes per direction on each arm, anticlockwise from the first.
        first_angle_deg: direction of the first arm [deg].
        arm_length: from the loop to each arm's end [m].
        split_dist: the arm's two-way way splits into two carriageways this far
            beyond the loop [m].
        half_gap: half the distance between the two carriageways near the loop [m].
        attach_deg: the carriageways meet the loop this many degrees either side
            of the arm's axis.
        slip_arms: arms whose incoming traffic has a slip road into the next
            arm anticlockwise (a right turn that skips the loop).
        slip_dist: the slip leaves and rejoins the carriageways this far beyond the loop [m].
        slip_handle: tangent length of the slip's Bezier curve [m].
        speed_kmh, slip_speed_kmh: speed limits [km/h].
    """

    origin: Origin = Origin(9.010700, 38.761200)
    loop_radius: float = 40.0
    loop_lanes: int = 3
    arm_lanes: tuple[int, ...] = (3, 2, 3, 2, 3, 2)
    first_angle_deg: float = 0.0
    arm_length: float = 200.0
    split_dist: float = 95.0
    half_gap: float = 9.0
    attach_deg: float = 14.0
    slip_arms: tuple[int, ...] = (0, 2, 4)
    slip_dist: float = 50.0
    slip_handle: float = 25.0
    speed_kmh: int = 50
    slip_speed_kmh: int = 30


MESKEL = MeskelParams()


def meskel_angle(p: MeskelParams, k: int) -> float:
    return math.radians(p.first_angle_deg) + 2 * math.pi * (k % len(p.arm_lanes)) / len(p.arm_lanes)


def meskel_point(p: MeskelParams, k: int, dist: float, side: float = 0.0) -> Point:
    """``dist`` [m] beyond the loop on arm ``k``, ``side`` [m] to its left (seen outwards)."""
    th = meskel_angle(p, k)
    return add(polar((0.0, 0.0), p.loop_radius + dist, th), unit(th + math.pi / 2), side)


def build_meskel(p: MeskelParams = MESKEL) -> tuple[OsmBuilder, tuple[RouteSpec, ...]]:
    osm = OsmBuilder(p.origin)
    num = len(p.arm_lanes)
    delta = math.radians(p.attach_deg)
    attach = []
    for k in range(num):
        th = meskel_angle(p, k)
        attach += [th + delta, th - delta]
    att = ring(osm, (0.0, 0.0), p.loop_radius, attach, clockwise=False, step_deg=10.0,
               tags={"highway": "primary", "lanes": p.loop_lanes, "maxspeed": p.speed_kmh,
                     "name": "Meskel Square"})
    slip_from, slip_to = {}, {}
    for k, lanes in enumerate(p.arm_lanes):
        th = meskel_angle(p, k)
        split = osm.node(meskel_point(p, k, p.split_dist))
        end = osm.node(meskel_point(p, k, p.arm_length))
        osm.way([split, end], {"highway": "primary", "lanes": 2 * lanes, "lanes:forward": lanes,
                               "lanes:backward": lanes, "maxspeed": p.speed_kmh, "name": f"Arm {k}"})
        # Right-hand traffic: seen outwards, the incoming carriageway is on the left.
        taper = p.split_dist - 25.0
        cw = {"highway": "primary", "lanes": lanes, "oneway": "yes", "maxspeed": p.speed_kmh}
        in_taper, in_slip = osm.nodes_at([meskel_point(p, k, taper, p.half_gap),
                                          meskel_point(p, k, p.slip_dist, p.half_gap)])
        osm.way([split, in_taper, in_slip, att[th + delta]], {**cw, "name": f"Arm {k} in"})
        out_slip, out_taper = osm.nodes_at([meskel_point(p, k, p.slip_dist, -p.half_gap),
                                            meskel_point(p, k, taper, -p.half_gap)])
        osm.way([att[th - delta], out_slip, out_taper, split], {**cw, "name": f"Arm {k} out"})
        slip_from[k], slip_to[k] = in_slip, out_slip
    for k in p.slip_arms:
        j = (k + 1) % num
        p0 = meskel_point(p, k, p.slip_dist, p.half_gap)
        p3 = meskel_point(p, j, p.slip_dist, -p.half_gap)
        p1 = add(p0, unit(meskel_angle(p, k) + math.pi), p.slip_handle)
        p2 = add(p3, unit(meskel_angle(p, j)), -p.slip_handle)
        inner = osm.nodes_at(bezier(p0, p1, p2, p3, 8)[1:-1])
        osm.way([slip_from[k], *inner, slip_to[j]], {
            "highway": "primary_link", "lanes": 1, "oneway": "yes", "maxspeed": p.slip_speed_kmh,
            "name": f"Slip {k}-{j}"})

    def arm_in(k, dist=190.0):
        return Anchor(meskel_point(p, k, dist), math.degrees(meskel_angle(p, k)) + 180.0)

    def arm_out(k, dist=130.0):
        return Anchor(meskel_point(p, k, dist), math.degrees(meskel_angle(p, k)))

    def carriageway_in(k, dist=60.0):  # on arm k's incoming carriageway, past the split
        return Anchor(meskel_point(p, k, dist, p.half_gap), math.degrees(meskel_angle(p, k)) + 180.0)

    # Arms 0 to 4 in are training routes' starts and arms 1, 3 and 5 out their
    # goals: the held-out routes start on arm 5 or past an arm's split, and leave
    # by arms 0, 2 and 4 (the rule of sim2d.scene_writer.route_leaks).

    routes = (
        RouteSpec("train-0", "train", arm_in(0), arm_out(1), 101, "arm 0 -> slip 0-1 -> arm 1"),
        RouteSpec("train-1", "train", arm_in(1), arm_out(3), 102, "arm 1 -> loop, two arms on -> arm 3"),
        RouteSpec("train-2", "train", arm_in(2), arm_out(5), 103, "arm 2 -> loop, straight across -> arm 5"),
        RouteSpec("train-3", "train", arm_in(3), arm_out(1), 104, "arm 3 -> loop, most of the way round -> arm 1"),
        RouteSpec("train-4", "train", arm_in(4), arm_out(5), 105, "arm 4 -> slip 4-5 -> arm 5"),
        RouteSpec("test-0", "test", arm_in(5, 180.0), arm_out(0, 140.0), 201, "arm 5 -> loop, one arm on -> arm 0"),
        RouteSpec("test-1", "test", arm_in(5, 180.0), arm_out(2, 140.0), 202, "arm 5 -> loop, straight across -> arm 2"),
        RouteSpec("test-2", "test", carriageway_in(0), arm_out(4, 140.0), 203,
                  "arm 0, past the split -> loop, four arms on -> arm 4"),
        RouteSpec("test-3", "test", carriageway_in(1, 75.0), arm_out(2, 140.0), 204,
                  "arm 1, past the split -> loop, one arm on -> arm 2"),
        RouteSpec("test-4", "test", carriageway_in(4), arm_out(2, 140.0), 205,
                  "arm 4, past the split -> loop, most of the way round -> arm 2"),
    )
    return osm, routes


# -------------------------------------------------------------------- highway


@dataclass(frozen=True)
class HighwayParams:
    """A dual three-lane expressway with an exit and an entry ramp per direction
    and a local road along each side; left-hand traffic.

    The eastbound carriageway is the northern one (left-hand traffic); its
    ramps leave and join on its left, the northern kerb side. The westbound
    half is the eastbound half turned by 180 degrees.

    Attributes:
        origin: the middle of the expressway's west end (Ayer Rajah Expressway).
        length: expressway length [m].
        half_gap: from the middle to each carriageway's centre line [m].
        lanes: lanes per carriageway.
        speed_kmh, ramp_speed_kmh, local_speed_kmh: speed limits [km/h].
        local_offset: from the middle to each local road [m].
        exit_x, exit_end_x: eastbound off-ramp leaves the carriageway / meets
            the local road at these x [m].
        entry_x, entry_start_x: eastbound on-ramp joins the carriageway / leaves
            the local road at these x [m].
        ramp_offset: a ramp runs this far [m] beside the carriageway's centre
            line (half its width plus half a lane: where the added lane lies) ...
        ramp_run: ... over this length [m], after (before) a shallow join of
            the same length.
    """

    origin: Origin = Origin(1.296600, 103.776400)
    length: float = 900.0
    half_gap: float = 10.0
    lanes: int = 3
    speed_kmh: int = 90
    ramp_speed_kmh: int = 60
    local_speed_kmh: int = 50
    local_offset: float = 60.0
    exit_x: float = 200.0
    exit_end_x: float = 400.0
    entry_start_x: float = 520.0
    entry_x: float = 640.0
    ramp_offset: float = 6.4
    ramp_run: float = 40.0


HIGHWAY = HighwayParams()


def build_highway(p: HighwayParams = HIGHWAY) -> tuple[OsmBuilder, tuple[RouteSpec, ...]]:
    osm = OsmBuilder(p.origin)
    main = {"highway": "motorway", "lanes": p.lanes, "oneway": "yes", "maxspeed": p.speed_kmh}
    ramp = {"highway": "motorway_link", "lanes": 1, "oneway": "yes", "maxspeed": p.ramp_speed_kmh}
    local = {"highway": "secondary", "lanes": 2, "maxspeed": p.local_speed_kmh}
    for sign, bound in ((1.0, "East"), (-1.0, "West")):
        def pt(x, y):  # eastbound half as drawn; the westbound half turned by 180 deg
            return (x, y) if sign > 0 else (p.length - x, -y)

        y, yl = p.half_gap, p.local_offset
        w0, w_exit, w_entry, w1 = osm.nodes_at([pt(0.0, y), pt(p.exit_x, y), pt(p.entry_x, y), pt(p.length, y)])
        osm.way([w0, w_exit, w_entry, w1], {**main, "name": f"Expressway {bound}bound"})
        l0, l_exit, l_entry, l1 = osm.nodes_at([pt(0.0, yl), pt(p.exit_end_x, yl), pt(p.entry_start_x, yl),
                                                 pt(p.length, yl)])
        osm.way([l0, l_exit, l_entry, l1], {**local, "name": f"{bound} local road"})
        # A ramp leaves (joins) at a shallow angle, runs beside the carriageway
        # where netconvert puts the deceleration (acceleration) lane, then
        # bends round to meet the local road square on.
        ys = y + p.ramp_offset
        exit_pts = [(p.exit_x + p.ramp_run, ys)] + bezier(
            (p.exit_x + 2 * p.ramp_run, ys), (p.exit_end_x, ys), (p.exit_end_x, (ys + yl) / 2),
            (p.exit_end_x, yl), 10)[:-1]
        osm.way([w_exit, *osm.nodes_at(pt(*q) for q in exit_pts), l_exit],
                {**ramp, "name": f"{bound}bound exit"})
        entry_pts = bezier((p.entry_start_x, yl), (p.entry_start_x, (ys + yl) / 2), (p.entry_start_x, ys),
                           (p.entry_x - 2 * p.ramp_run, ys), 10)[1:] + [(p.entry_x - p.ramp_run, ys)]
        osm.way([l_entry, *osm.nodes_at(pt(*q) for q in entry_pts), w_entry],
                {**ramp, "name": f"{bound}bound entry"})

    def east(x):
        return Anchor((x, p.half_gap), 0.0)

    def west(x):
        return Anchor((x, -p.half_gap), 180.0)

    def local(x, y, heading):
        return Anchor((x, y), heading)

    L, yl = p.length, p.local_offset
    # The held-out routes start and end on roads no training route starts or ends
    # on (the rule of sim2d.scene_writer.route_leaks): where a carriageway gains a
    # lane for a ramp, netconvert makes that stretch a road of its own.
    routes = (
        RouteSpec("train-0", "train", east(30.0), east(450.0), 101, "eastbound past the exit's deceleration lane"),
        RouteSpec("train-1", "train", east(60.0), local(470.0, yl, 0.0), 102, "eastbound -> exit -> local road east"),
        RouteSpec("train-2", "train", local(440.0, yl, 0.0), east(p.entry_x + 80.0), 103,
                  "local road east -> entry -> along the eastbound acceleration lane"),
        RouteSpec("train-3", "train", west(880.0), west(480.0), 104, "westbound past the exit's deceleration lane"),
        RouteSpec("train-4", "train", local(700.0, yl, 180.0), east(p.entry_x + 60.0), 105,
                  "local road west -> entry -> eastbound"),
        RouteSpec("test-0", "test", west(L - 120.0), local(L - 470.0, -yl, 180.0), 201,
                  "westbound from the exit's deceleration lane -> exit -> local road west"),
        RouteSpec("test-1", "test", local(L - 440.0, -yl, 180.0), west(L - p.entry_x - 80.0), 202,
                  "local road west -> entry -> along the westbound acceleration lane"),
        RouteSpec("test-2", "test", east(p.entry_x + 20.0), east(L - 20.0), 203,
                  "eastbound from the entry's merge to the end"),
        RouteSpec("test-3", "test", west(L - 120.0), local(L - 330.0, -yl, 0.0), 204,
                  "westbound from the exit's deceleration lane -> exit -> local road east"),
        RouteSpec("test-4", "test", west(600.0), west(120.0), 205, "westbound through the entry's merge"),
    )
    return osm, routes


# ------------------------------------------------------------------ small maps


@dataclass(frozen=True)
class SmallParams:
    """Parameters shared by the small test maps (right-hand traffic).

    Attributes:
        origin: local (0, 0) (an arbitrary spot: Karlsruhe, right-hand traffic).
        arm_length: length of each arm from the junction [m].
        straight_length: length of the straight road [m].
        roundabout_radius: radius of the small roundabout [m].
        speed_kmh: speed limit [km/h].
    """

    origin: Origin = Origin(49.009400, 8.404400)
    arm_length: float = 150.0
    straight_length: float = 300.0
    roundabout_radius: float = 18.0
    speed_kmh: int = 50


SMALL = SmallParams()


def build_straight(p: SmallParams = SMALL) -> tuple[OsmBuilder, tuple[RouteSpec, ...]]:
    osm = OsmBuilder(p.origin)
    ids = osm.nodes_at([(0.0, 0.0), (p.straight_length, 0.0)])
    osm.way(ids, {"highway": "primary", "lanes": 2, "oneway": "yes", "maxspeed": p.speed_kmh, "name": "Straight"})
    L = p.straight_length
    routes = (
        RouteSpec("train-0", "train", Anchor((10.0, -1.6), 0.0), Anchor((L - 10.0, -1.6), 0.0), 101, "end to end"),
        RouteSpec("test-0", "test", Anchor((30.0, 1.6), 0.0), Anchor((L - 40.0, 1.6), 0.0), 201, "most of the way"),
    )
    return osm, routes


def build_tjunction(p: SmallParams = SMALL) -> tuple[OsmBuilder, tuple[RouteSpec, ...]]:
    osm = OsmBuilder(p.origin)
    a = p.arm_length
    centre = osm.node((0.0, 0.0))
    road = {"highway": "secondary", "lanes": 2, "maxspeed": p.speed_kmh}
    west, east, south = osm.nodes_at([(-a, 0.0), (a, 0.0), (0.0, -a)])
    osm.way([west, centre, east], {**road, "name": "Main road"})
    osm.way([centre, south], {**road, "highway": "tertiary", "name": "Side road"})
    routes = (
        RouteSpec("train-0", "train", Anchor((-a + 10, 0.0), 0.0), Anchor((a - 20, 0.0), 0.0), 101, "west -> east, straight on"),
        RouteSpec("train-1", "train", Anchor((0.0, -a + 10), 90.0), Anchor((a - 20, 0.0), 0.0), 102, "south -> east, right turn"),
        RouteSpec("test-0", "test", Anchor((a - 10, 0.0), 180.0), Anchor((0.0, -a + 20), 270.0), 201, "east -> south, left turn"),
        RouteSpec("test-1", "test", Anchor((a - 10, 0.0), 180.0), Anchor((-a + 20, 0.0), 180.0), 202, "east -> west, straight on"),
    )
    return osm, routes


def build_crossroads(p: SmallParams = SMALL) -> tuple[OsmBuilder, tuple[RouteSpec, ...]]:
    osm = OsmBuilder(p.origin)
    a = p.arm_length
    centre = osm.node((0.0, 0.0))
    names = ("East", "North", "West", "South")
    for k, name in enumerate(names):
        end = osm.node(polar((0.0, 0.0), a, k * math.pi / 2))
        # Drawn towards the junction: forward lanes approach it.
        osm.way([end, centre], {
            "highway": "secondary", "lanes": 5, "lanes:forward": 3, "lanes:backward": 2,
            "turn:lanes:forward": "left|through|through;right", "maxspeed": p.speed_kmh,
            "name": f"{name} arm"})

    def into(k, dist=a - 10.0):
        return Anchor(polar((0.0, 0.0), dist, k * math.pi / 2), math.degrees(k * math.pi / 2) + 180.0)

    def out(k, dist=a - 20.0):
        return Anchor(polar((0.0, 0.0), dist, k * math.pi / 2), math.degrees(k * math.pi / 2))

    routes = (
        RouteSpec("train-0", "train", into(0), out(2), 101, "east -> west, straight on"),
        RouteSpec("train-1", "train", into(3), out(2), 102, "south -> west, left turn"),
        RouteSpec("train-2", "train", into(1), out(2), 103, "north -> west, right turn"),
        RouteSpec("test-0", "test", into(2), out(1), 201, "west -> north, left turn"),
        RouteSpec("test-1", "test", into(2), out(0), 202, "west -> east, straight on"),
        RouteSpec("test-2", "test", into(2), out(3), 203, "west -> south, right turn"),
    )
    return osm, routes


def build_roundabout(p: SmallParams = SMALL) -> tuple[OsmBuilder, tuple[RouteSpec, ...]]:
    osm = OsmBuilder(p.origin)
    r, a = p.roundabout_radius, p.arm_length
    angles = [k * math.pi / 2 for k in range(4)]
    att = ring(osm, (0.0, 0.0), r, angles, clockwise=False, step_deg=22.5,
               tags={"highway": "secondary", "lanes": 1, "maxspeed": 30, "name": "Roundabout"})
    names = ("East", "North", "West", "South")
    for th, name in zip(angles, names):
        end = osm.node(polar((0.0, 0.0), r + a, th))
        osm.way([att[th], end], {"highway": "secondary", "lanes": 2, "maxspeed": p.speed_kmh,
                                 "name": f"{name} arm"})

    def into(k, dist=a - 10.0):
        return Anchor(polar((0.0, 0.0), r + dist, angles[k]), math.degrees(angles[k]) + 180.0)

    def out(k, dist=a - 30.0):
        return Anchor(polar((0.0, 0.0), r + dist, angles[k]), math.degrees(angles[k]))

    routes = (
        RouteSpec("train-0", "train", into(0), out(1), 101, "east -> first exit -> north"),
        RouteSpec("train-1", "train", into(2), out(0), 102, "west -> second exit -> east"),
        RouteSpec("test-0", "test", into(3), out(2), 201, "south -> third exit -> west"),
        RouteSpec("test-1", "test", into(1), out(3), 202, "north -> second exit -> south"),
    )
    return osm, routes


PAPER_CROWD = (75, 25, 10)
SMALL_CROWD = (10, 3, 3)

MAPS: tuple[MapSpec, ...] = (
    MapSpec("magic", True, build_magic, PAPER_CROWD,
            "Five mini roundabouts on a ring around a central ring that runs the other way "
            "(after Swindon's Magic Roundabout). Left-hand traffic, as in the UK.", 150.0, 500.0),
    MapSpec("meskel", False, build_meskel, PAPER_CROWD,
            "A three-lane one-way loop with six dual-carriageway arms and right-turn slip roads "
            "(after Meskel Square, Addis Ababa). Right-hand traffic, as in Ethiopia.", 150.0, 500.0),
    MapSpec("highway", True, build_highway, PAPER_CROWD,
            "A dual three-lane expressway with exit and entry ramps and local roads "
            "(after Singapore's Ayer Rajah Expressway). Left-hand traffic, as in Singapore.", 150.0, 500.0),
    MapSpec("straight", False, build_straight, SMALL_CROWD,
            "Test map: a straight one-way road with two lanes. Right-hand traffic "
            "(the simulator's default).", 100.0),
    MapSpec("tjunction", False, build_tjunction, SMALL_CROWD,
            "Test map: a T-junction of two-way roads. Right-hand traffic (the simulator's default).", 100.0),
    MapSpec("crossroads", False, build_crossroads, SMALL_CROWD,
            "Test map: a four-way junction of two-way roads with turn lanes "
            "(left | through | through;right). Right-hand traffic (the simulator's default).", 100.0),
    MapSpec("roundabout", False, build_roundabout, SMALL_CROWD,
            "Test map: a small four-arm roundabout, anticlockwise. Right-hand traffic "
            "(the simulator's default).", 100.0),
)


# --------------------------------------------------------------------- writing


def _strip_timestamp(net_path: Path) -> None:
    # netconvert writes "<!-- generated on <time> by Eclipse SUMO netconvert ...":
    # drop the time so that the same input gives the same bytes.
    data = net_path.read_bytes()
    new = re.sub(rb"<!-- generated on \S+ by", b"<!-- generated by", data, count=1)
    if new != data:
        net_path.write_bytes(new)


def local_to_net(osm: OsmBuilder, net_path: Path) -> np.ndarray:
    """The map from the local frame to network coordinates, as a (2, 3) matrix.

    netconvert projects lat/lon to UTM and shifts the result; over a map of a
    kilometre that is an affine map to a few centimetres, fitted here on the OSM nodes that became junctions of their own.
    """
    import sumolib

    net = sumolib.net.readNet(str(net_path))
    src, dst = [], []
    for node in net.getNodes():
        if node.getID().isdigit() and int(node.getID()) in osm.nodes:
            src.append(osm.nodes[int(node.getID())])
            dst.append(node.getCoord()[:2])
    if len(src) < 2:
        raise RuntimeError(f"{net_path}: too few junctions ({len(src)}) to place the routes")
    src, dst = np.asarray(src), np.asarray(dst)
    ones = np.ones(len(src))
    if np.linalg.matrix_rank(np.column_stack([src, ones])) == 3:
        sol, *_ = np.linalg.lstsq(np.column_stack([src, ones]), dst, rcond=None)
        transform = sol.T
    else:  # junctions on one line (a straight road): a similarity x -> [[a, -b], [b, a]] x + t
        zeros = np.zeros(len(src))
        rows = np.empty((2 * len(src), 4))
        rows[0::2] = np.column_stack([src[:, 0], -src[:, 1], ones, zeros])
        rows[1::2] = np.column_stack([src[:, 1], src[:, 0], zeros, ones])
        (a, b, tx, ty), *_ = np.linalg.lstsq(rows, dst.reshape(-1), rcond=None)
        transform = np.array([[a, -b, tx], [b, a, ty]])
    resid = np.abs(src @ transform[:, :2].T + transform[:, 2] - dst).max()
    if resid > 0.1:
        raise RuntimeError(f"{net_path}: local frame -> network is not affine (residual {resid:.3f} m)")
    return transform


def snap(graph: LaneGraph, transform: np.ndarray, anchor: Anchor) -> tuple[Point, float]:
    """A route point on a lane centreline, and the lane's heading there [rad].

    Raises:
        RuntimeError: the anchor lands on a junction lane or on no lane.
    """
    xy = transform @ np.array([anchor.xy[0], anchor.xy[1], 1.0])
    h = math.radians(anchor.heading_deg)
    d = transform[:, :2] @ np.array([math.cos(h), math.sin(h)])
    pose = graph.locate(xy, math.atan2(d[1], d[0]), max_dist=8.0, heading_tol=math.radians(30.0))
    if graph.graph.nodes[pose.lane]["is_junction"]:
        raise RuntimeError(f"{anchor} lands on junction lane {graph.lane_ids[pose.lane]}")
    line = graph.polyline(pose.lane)
    p = line.point_at(pose.s)
    return (round(float(p[0]), 2), round(float(p[1]), 2)), round(float(line.heading_at(pose.s)), 4)


def build_map(spec: MapSpec, out_dir: Path = MAPS_DIR) -> dict[str, float]:
    """Write ``NAME.osm``, ``NAME.net.xml`` and ``NAME.toml`` into ``out_dir``.

    Returns:
        The length of each route's path [m], by route name.

    Raises:
        RuntimeError: a route cannot be placed or is too short or too long.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    osm, route_specs = spec.build()
    osm_path = out_dir / f"{spec.name}.osm"
    net_path = out_dir / f"{spec.name}.net.xml"
    scene_path = out_dir / f"{spec.name}.toml"
    osm_path.write_text(osm.xml(), encoding="utf-8")
    import_osm(osm_path, net_path, lefthand=spec.lefthand)
    _strip_timestamp(net_path)
    graph = load_lane_graph(net_path)
    transform = local_to_net(osm, net_path)
    placed = []
    for r in route_specs:
        start, heading = snap(graph, transform, r.start)
        goal, _ = snap(graph, transform, r.goal)
        length = graph.route(start, goal, start_heading=heading).length
        if not spec.min_route_m <= length <= spec.max_route_m:
            raise RuntimeError(f"{spec.name} {r.name}: path is {length:.1f} m, "
                               f"outside [{spec.min_route_m:g}, {spec.max_route_m:g}] m")
        placed.append(scene_writer.SceneRoute(scene_writer.RouteChoice(start, goal, heading, length),
                                              r.name, r.split, r.seed, note=r.note))
    num_cars, num_bikes, num_pedestrians = spec.crowd
    crowd = {"num_cars": num_cars, "num_bikes": num_bikes, "num_pedestrians": num_pedestrians}
    text = scene_writer.scene_text(spec.name, net_path.name, spec.lefthand, placed, crowd, spec.description,
                                   [SCENE_NOTE], osm=osm_path.name, lengths=False)
    scene_path.write_text(text, encoding="utf-8")
    scene = load_scene(scene_path)  # the file reads back, with the routes as placed
    return {route.name: round(scene.route_path(route).length, 1) for route in scene.routes}


def main(argv: list[str] | None = None, out_dir: Path | None = None) -> int:
    """Write the chosen maps (all by default) into ``out_dir`` (default ``maps/``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help=f"maps to write (default: all of {[m.name for m in MAPS]})")
    parser.add_argument("-o", "--out-dir", type=Path, default=out_dir or MAPS_DIR, help="output folder")
    args = parser.parse_args(argv)
    known = {m.name: m for m in MAPS}
    unknown = [n for n in args.names if n not in known]
    if unknown:
        parser.error(f"unknown maps {unknown}; known: {sorted(known)}")
    for spec in (known[n] for n in args.names) if args.names else MAPS:
        lengths = build_map(spec, args.out_dir)
        print(f"{spec.name}: routes " + ", ".join(f"{k} {v:g} m" for k, v in lengths.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
