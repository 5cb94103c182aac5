"""Candidate paths from kernels against the lane graph (their twin), and pedestrian crossings."""

from pathlib import Path

import numpy as np
import pytest

from sim2d import intentions, paths
from sim2d.lane_graph import load_lane_graph

ROOT = Path(__file__).resolve().parents[2]
SUMMIT = ROOT.parent / "shared" / "maps" / "summit"
MAPS = [ROOT / "maps" / "magic.net.xml", ROOT / "maps" / "roundabout.net.xml", SUMMIT / "magic.summit.net.xml"]


def _graph(path):
    if not path.is_file():
        pytest.skip(f"{path} is not there (project maps not generated yet, or ../shared/maps/summit absent)")
    return load_lane_graph(path)


def _buffers(m=6, p=64):
    k = intentions.K_MAX
    return (np.zeros((m, p, 2)), np.zeros(m, np.int64), np.zeros(m, np.int64), np.zeros((m, k), np.int64),
            np.zeros((m, k)), np.zeros((m, k)), np.zeros((m, k)))


@pytest.mark.parametrize("path", MAPS, ids=lambda p: p.name)
def test_vehicle_candidates_match_lane_graph(path):
    g = _graph(path)
    a = g.arrays
    route = np.zeros(g.num_lanes, dtype=bool)
    scratch = intentions.work_buffer()
    out = _buffers()
    for lane in range(g.num_lanes):
        for s in (0.0, 0.5 * a.length[lane]):
            m = intentions.vehicle_candidates(lane, s, a.points, a.arc, a.lane_start, a.length, a.is_junction,
                                              a.succ_start, a.succ, a.left, a.right, route, 63.0, 12.0, 1.0,
                                              scratch, *out)
            ref = [r for r in g.candidate_paths(lane, s, length=63.0, max_paths=6) if r.polyline.length >= 1.0]
            assert m == len(ref)
            for k, r in enumerate(ref):
                pts, n = paths.resample_np(r.polyline.points, 1.0, 64, max_length=63.0)
                assert out[1][k] == n
                np.testing.assert_allclose(out[0][k, :n], pts, atol=1e-6)
                assert (out[2][k] in (intentions.LANE_CHANGE, intentions.CUT_IN)) == (r.kind in ("left", "right"))
                # The first piece is the lane the path starts on (after a lane change's lead-in).
                assert out[3][k, 0] == r.lanes[0]


def test_turns_and_cut_ins_are_labelled():
    g = _graph(MAPS[0] if MAPS[0].is_file() else MAPS[2])
    a = g.arrays
    scratch = intentions.work_buffer()
    out = _buffers()
    on_route = np.ones(g.num_lanes, dtype=bool)
    seen = set()
    for lane in range(g.num_lanes):
        m = intentions.vehicle_candidates(lane, 0.0, a.points, a.arc, a.lane_start, a.length, a.is_junction,
                                          a.succ_start, a.succ, a.left, a.right, on_route, 63.0, 12.0, 1.0,
                                          scratch, *out)
        kinds = out[2][:m].tolist()
        keep = [k for k in kinds if k in (intentions.STRAIGHT, intentions.TURN)]
        assert keep.count(intentions.STRAIGHT) == 1
        assert intentions.LANE_CHANGE not in kinds      # every lane is on the "route": changes are cut-ins
        seen |= set(kinds)
    assert {intentions.STRAIGHT, intentions.TURN, intentions.CUT_IN} <= seen


def test_crossings_match_numpy_and_paths_stay_on_sidewalks():
    g = _graph(SUMMIT / "magic.summit.net.xml")
    sw = intentions.compile_sidewalks(g)
    assert sw.num_sidewalks > 0
    rng = np.random.default_rng(8)
    seg_a = np.concatenate([sw.points[sw.start[w]:sw.start[w + 1] - 1] for w in range(sw.num_sidewalks)])
    seg_b = np.concatenate([sw.points[sw.start[w] + 1:sw.start[w + 1]] for w in range(sw.num_sidewalks)])
    found = 0
    for v in rng.choice(len(sw.points), 200, replace=False):
        w = int(np.searchsorted(sw.start, v, side="right") - 1)
        k = min(v, sw.start[w + 1] - 2)
        t = sw.points[k + 1] - sw.points[k]
        n = np.array([-t[1], t[0]]) / np.hypot(*t) * sw.side[w]
        # NumPy twin of the ray cast: all segments at once.
        e = seg_b - seg_a
        den = n[0] * e[:, 1] - n[1] * e[:, 0]
        wv = seg_a - sw.points[v]
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = (wv[:, 0] * e[:, 1] - wv[:, 1] * e[:, 0]) / den
            uu = (wv[:, 0] * n[1] - wv[:, 1] * n[0]) / den
        ok = (np.abs(den) > 1e-12) & (tt >= 2.0) & (tt <= 30.0) & (uu >= 0) & (uu <= 1)
        ref = tt[ok].min() if ok.any() else np.inf
        assert sw.cross_t[v] == pytest.approx(ref, abs=1e-9) if np.isfinite(ref) else np.isinf(sw.cross_t[v])
        found += np.isfinite(ref)
    assert found > 20
    # Walking paths lie on the sidewalk; crossings start on one and end on one, across the road.
    scratch = intentions.work_buffer()
    out = _buffers()
    crossings = 0
    for v in rng.choice(len(sw.points), 60, replace=False):
        w = int(np.searchsorted(sw.start, v, side="right") - 1)
        s = float(v - sw.start[w]) * sw.ds
        m = intentions.pedestrian_candidates(w, s, 1.0, sw.points, sw.start, sw.cross_t, sw.cross_w, sw.cross_v,
                                             63.0, 1.0, scratch, *out)
        if m == 0:
            continue
        walk = out[0][0, :out[1][0]]
        d = np.min(np.hypot(*(walk[:, None, :] - sw.points[None, :, :]).transpose(2, 0, 1)), axis=1)
        assert d.max() < 0.5 * sw.ds + 1e-6   # within half a spacing of a sidewalk vertex
        if m > 1:
            crossings += 1
            assert out[2][1] == intentions.CROSS
            cross = out[0][1, :out[1][1]]
            middle = cross[min(5, len(cross) - 1)]
            assert g.road_polygon.contains(__import__("shapely").geometry.Point(middle))
    assert crossings > 0
