"""The viser scene: the lane network once, then the ego, the agents and the attention per frame.

Node names (the tests look them up):

- ``/map/road``: the lanes' surface, one mesh.
- ``/map/lanes``: lane edges and centrelines, one line-segment node; junction
  lanes show only their centreline, in the junction colour.
- ``/ego/route``, ``/ego/body``, ``/ego/label``: the ego's reference path
  ahead of it, its body, and its action and speed.
- ``/agents``: every exo-agent as one batched mesh, coloured by kind; the
  highlighted one blue. Clicking an instance highlights that agent.
- ``/attention/highlight``: the highlighted agent's intention paths, coloured
  by attention rank (:mod:`viz.palette`).
- ``/attention/others``: every other observed agent's most-attended path, dotted
  in a pale purple (the top rank, paled so the highlighted agent stands out).

All per-frame updates are sent inside one ``server.atomic()`` block, so every
browser applies a frame at once.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import viser

from sim2d import world as world_mod
from viz import geometry, palette
from viz.frame import Frame
from viz.panel import ACTION_LABELS

# Heights of the layers above the ground [m]: far enough apart that the depth buffer
# keeps their order from a camera tens of metres away (no z-fighting between lines on one lane).
Z_ROAD, Z_LANES, Z_ROUTE, Z_OTHERS, Z_HIGHLIGHT = 0.0, 0.05, 0.25, 0.35, 0.5
# Line widths in screen pixels, so paths stay readable however far the camera is.
HIGHLIGHT_THICKNESS, OTHERS_THICKNESS, ROUTE_THICKNESS, LANE_THICKNESS = 6.0, 3.5, 4.0, 1.5
_HIDDEN_Z = -1000.0


def lane_geometry(lane_graph) -> dict[str, np.ndarray]:
    """Road surface and lane lines of a :class:`sim2d.lane_graph.LaneGraph`.

    Returns:
        ``road_vertices`` (V, 3), ``road_faces`` (F, 3), ``line_points`` (S, 2, 3),
        ``line_colours`` (S, 2, 3) uint8, ``is_junction_line`` (S,) bool.
    """
    verts, faces, segs, cols, junction = [], [], [], [], []
    offset = 0
    for i in range(lane_graph.num_lanes):
        pts = np.asarray(lane_graph.polyline(i).points, dtype=np.float64)
        node = lane_graph.graph.nodes[i]
        width, is_junction = float(node["width"]), bool(node["is_junction"])
        v, f = geometry.strip_mesh(pts, width, Z_ROAD)
        verts.append(v)
        faces.append(f + offset)
        offset += len(v)
        pieces = [(geometry.polyline_segments(pts, Z_LANES),
                   palette.JUNCTION_CENTRELINE if is_junction else palette.CENTRELINE)]
        if not is_junction:
            left, right = geometry.lane_edges(pts, width)
            pieces += [(geometry.polyline_segments(left, Z_LANES), palette.LANE_EDGE),
                       (geometry.polyline_segments(right, Z_LANES), palette.LANE_EDGE)]
        for s, c in pieces:
            segs.append(s)
            cols.append(np.broadcast_to(np.array(c, dtype=np.uint8), s.shape).copy())
            junction.append(np.full(len(s), is_junction and c == palette.JUNCTION_CENTRELINE))
    return dict(road_vertices=np.concatenate(verts), road_faces=np.concatenate(faces),
                line_points=np.concatenate(segs), line_colours=np.concatenate(cols),
                is_junction_line=np.concatenate(junction))


def attention_lines(frame: Frame, highlight_id: int | None) -> tuple[dict, dict]:
    """Line segments of the attention layer.

    Returns:
        Two dicts with ``points`` (S, 2, 3) and ``colours`` (S, 2, 3) uint8: the
        highlighted agent's paths (solid, rank colours; highlighted agent's
        ``levels`` (M,) too) and the other observed agents' most-attended paths (dotted).
    """
    hi_pts, hi_cols, lo_pts, lo_cols = [], [], [], []
    levels = np.full(frame.path_valid.shape[1], -1)
    if frame.is_decision:
        slot_hi = -1 if highlight_id is None else frame.observed_slot(highlight_id)
        all_levels = palette.rank_levels(frame.q, frame.path_valid)
        for slot in np.flatnonzero(frame.obs_valid & frame.path_valid.any(axis=1)):
            valid = frame.path_valid[slot]
            if slot == slot_hi:
                levels = all_levels[slot]
                # Low ranks first, so the most-attended path is drawn over the others where they overlap.
                order = sorted(np.flatnonzero(valid), key=lambda m: (levels[m], frame.q[slot, m]))
                for rank, m in enumerate(order):
                    n = int(frame.path_num_points[slot, m])
                    seg = geometry.polyline_segments(frame.paths[slot, m, :n], Z_HIGHLIGHT + 0.05 * rank)
                    hi_pts.append(seg)
                    hi_cols.append(np.broadcast_to(palette.RANK_COLOURS[levels[m]], seg.shape))
            else:
                m = int(np.argmax(np.where(valid, frame.q[slot], -np.inf)))
                n = int(frame.path_num_points[slot, m])
                seg = geometry.dotted_segments(frame.paths[slot, m, :n], Z_OTHERS)
                lo_pts.append(seg)
                lo_cols.append(np.broadcast_to(np.array(palette.MOST_ATTENDED, dtype=np.uint8), seg.shape))

    def pack(pts, cols):
        if not pts:
            return dict(points=np.zeros((0, 2, 3)), colours=np.zeros((0, 2, 3), dtype=np.uint8))
        return dict(points=np.concatenate(pts), colours=np.concatenate(cols).astype(np.uint8))

    return dict(pack(hi_pts, hi_cols), levels=levels), pack(lo_pts, lo_cols)


class SceneView:
    """The scene of one map in a viser server, redrawn from :class:`Frame`s.

    Args:
        server: the viser server.
        lane_graph: the map.
        on_agent_click: called with an agent id when a browser clicks that agent.
    """

    def __init__(self, server: viser.ViserServer, lane_graph, on_agent_click: Callable[[int], None] | None = None):
        self.server = server
        self.on_agent_click = on_agent_click
        self._capacity = 0
        self._instance_ids = np.zeros(0, dtype=np.int64)
        self._agents = None
        self.frame: Frame | None = None
        self.highlight_id: int | None = None
        self.route_points, self.route_ds, self._route_from = np.zeros((0, 2)), 1.0, -1
        server.scene.set_up_direction("+z")
        self.set_map(lane_graph)
        body_v, body_f = geometry.body_mesh()
        self._body_vertices, self._body_faces = body_v, body_f
        self.ego_body = None
        self.ego_label = server.scene.add_label("/ego/label", "", position=(0.0, 0.0, 3.0),
                                                font_screen_scale=1.2, anchor="bottom-center")
        self.route = server.scene.add_line_segments(
            "/ego/route", np.zeros((1, 2, 3)), palette.EGO, thickness=ROUTE_THICKNESS, thickness_units="screen", visible=False)
        self.highlight_lines = server.scene.add_line_segments(
            "/attention/highlight", np.zeros((1, 2, 3)), palette.PURPLE, thickness=HIGHLIGHT_THICKNESS,
            thickness_units="screen", visible=False)
        self.other_lines = server.scene.add_line_segments(
            "/attention/others", np.zeros((1, 2, 3)), palette.PURPLE, thickness=OTHERS_THICKNESS,
            thickness_units="screen", visible=False)

    # ------------------------------------------------------------------ static
    def set_map(self, lane_graph) -> None:
        """Draw a map's lanes (replacing any earlier map) and aim new browsers' cameras at it."""
        geo = lane_geometry(lane_graph)
        scene = self.server.scene
        self.road = scene.add_mesh_simple("/map/road", geo["road_vertices"], geo["road_faces"], color=palette.ROAD,
                                          side="double", flat_shading=True, cast_shadow=False,
                                          receive_shadow=False)
        self.lanes = scene.add_line_segments("/map/lanes", geo["line_points"],
                                             palette.for_lines(geo["line_colours"]),
                                             thickness=LANE_THICKNESS, thickness_units="screen")
        self.lane_geometry = geo
        xmin, ymin, xmax, ymax = lane_graph.bounds
        self.map_centre = np.array([(xmin + xmax) / 2.0, (ymin + ymax) / 2.0])
        self.map_extent = max(xmax - xmin, ymax - ymin, 20.0)

    def set_route(self, route: np.ndarray) -> None:
        """Set the ego's reference path, (R, 2) [m] at fixed vertex spacing; it is drawn ahead of the ego."""
        self.route_points = np.asarray(route, dtype=np.float64)[:, :2]
        steps = np.hypot(*np.diff(self.route_points, axis=0).T)
        self.route_ds = float(np.median(steps)) if len(steps) else 1.0
        self._route_from = -1

    def _draw_route(self, progress: float) -> None:
        start = int(np.clip(np.floor(progress / self.route_ds), 0, max(len(self.route_points) - 2, 0)))
        if start == self._route_from:
            return
        self._route_from = start
        seg = geometry.polyline_segments(self.route_points[start:], Z_ROUTE)
        if len(seg):
            self.route.points = seg.astype(np.float32)
            self.route.colors = np.broadcast_to(palette.for_lines(palette.EGO), seg.shape).copy()
        self.route.visible = bool(len(seg))

    def aim_camera(self, xy: np.ndarray, heading: float = np.pi / 2, client=None, height: float = 45.0) -> None:
        """Point one client's camera (or the initial camera of new ones) at ``xy`` from above and behind.

        Args:
            xy: (2,) the point to look at [m].
            heading: the direction the view faces [rad] (the camera sits behind, against it).
            client: a viser client, or None for the camera new browsers start with.
            height: camera height [m]; it looks at a point 0.25 times as far ahead of ``xy``
                from 0.6 times as far behind that point.
        """
        ahead = np.array([np.cos(heading), np.sin(heading)])
        # Look a little ahead of the point: what lies in front matters more than what is behind.
        look = np.asarray(xy, dtype=np.float64)[:2] + 0.25 * height * ahead
        eye = look - 0.6 * height * ahead
        target = (float(look[0]), float(look[1]), 0.0)
        position = (float(eye[0]), float(eye[1]), height)
        cam = self.server.initial_camera if client is None else client.camera
        # A client camera's position setter drags look_at along: set it first.
        cam.position = position
        cam.look_at = target
        if client is None:
            cam.up = (0.0, 0.0, 1.0)

    # ------------------------------------------------------------------ dynamic
    def _ensure_capacity(self, n: int) -> None:
        if n <= self._capacity and self._agents is not None:
            return
        self._capacity = max(64, 1 << int(np.ceil(np.log2(max(n, 1)))))
        k = self._capacity
        if self._agents is not None:
            self._agents.remove()
        self._agents = self.server.scene.add_batched_meshes_simple(
            "/agents", self._body_vertices, self._body_faces,
            batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (k, 1)), batched_positions=np.tile([0.0, 0.0, _HIDDEN_Z], (k, 1)),
            batched_scales=np.full((k, 3), 1e-3), batched_colors=np.tile(np.array(palette.CAR, np.uint8), (k, 1)),
            lod="off", flat_shading=True, cast_shadow=False, receive_shadow=False)
        self._agents.on_click(self._clicked)

    def _clicked(self, event) -> None:
        index = event.instance_index
        if index is None or not 0 <= index < len(self._instance_ids) or self.on_agent_click is None:
            return
        self.on_agent_click(int(self._instance_ids[index]))

    def show(self, frame: Frame, highlight_id: int | None) -> None:
        """Redraw the ego, the agents and the attention for ``frame``, in one atomic update."""
        n = len(frame.exo_id)
        with self.server.atomic():
            self._ensure_capacity(n)
            k = self._capacity
            pos = np.tile([0.0, 0.0, _HIDDEN_Z], (k, 1))
            scales = np.full((k, 3), 1e-3)
            colours = np.tile(np.array(palette.CAR, np.uint8), (k, 1))
            wxyz = np.tile([1.0, 0.0, 0.0, 0.0], (k, 1))
            pos[:n, :2] = frame.exo_xy
            pos[:n, 2] = 0.0
            scales[:n] = np.column_stack([frame.exo_length, frame.exo_width,
                                          geometry.KIND_HEIGHT[np.clip(frame.exo_kind, 0, 2)]])
            colours[:n] = palette.KIND_COLOURS[np.clip(frame.exo_kind, 0, 2)]
            if highlight_id is not None:
                colours[:n][frame.exo_id == highlight_id] = palette.HIGHLIGHT
            wxyz[:n] = geometry.yaw_quaternions(frame.exo_heading)
            self._instance_ids = frame.exo_id.copy()
            self._agents.batched_positions = pos.astype(np.float32)
            self._agents.batched_wxyzs = wxyz.astype(np.float32)
            self._agents.batched_scales = scales.astype(np.float32)
            self._agents.batched_colors = colours

            ego = frame.ego
            self._draw_route(float(ego[world_mod.EGO_PROGRESS]))
            if self.ego_body is None:
                v = self._body_vertices * np.array([ego[world_mod.EGO_LENGTH], ego[world_mod.EGO_WIDTH],
                                                    geometry.EGO_HEIGHT])
                self.ego_body = self.server.scene.add_mesh_simple("/ego/body", v, self._body_faces,
                                                                  color=palette.EGO, flat_shading=True,
                                                                  cast_shadow=False, receive_shadow=False)
            x, y = frame.ego_xy
            self.ego_body.position = (float(x), float(y), 0.0)
            self.ego_body.wxyz = tuple(geometry.yaw_quaternions(ego[world_mod.EGO_HEADING:world_mod.EGO_HEADING + 1])[0])
            self.ego_label.position = (float(x), float(y), geometry.EGO_HEIGHT + 1.0)
            self.ego_label.text = f"{ACTION_LABELS.get(frame.action, '-')}  {ego[world_mod.EGO_SPEED]:.1f} m/s"

            hi, lo = attention_lines(frame, highlight_id)
            for handle, lines in ((self.highlight_lines, hi), (self.other_lines, lo)):
                if len(lines["points"]):
                    handle.points = lines["points"].astype(np.float32)
                    handle.colors = palette.for_lines(lines["colours"])
                handle.visible = bool(len(lines["points"]))
        self.frame, self.highlight_id = frame, highlight_id
