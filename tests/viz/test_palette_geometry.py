"""The attention-rank colouring and the plain-array geometry of the view."""

from __future__ import annotations

import numpy as np
import pytest

from viz import geometry, palette


def test_rank_levels_spread_green_to_purple():
    q = np.array([[0.1, 0.4, 0.2, 0.3, 0.0, 0.0]])
    valid = np.array([[True, True, True, True, False, False]])
    assert palette.rank_levels(q, valid).tolist() == [[0, 3, 1, 2, -1, -1]]


@pytest.mark.parametrize("k, expected", [(1, [3]), (2, [0, 3]), (3, [0, 2, 3]), (4, [0, 1, 2, 3]),
                                         (6, [0, 1, 1, 2, 2, 3])])
def test_rank_levels_least_is_green_most_is_purple(k, expected):
    q = np.arange(1, k + 1, dtype=float)
    assert palette.rank_levels(q / q.sum(), np.ones(k, bool)).tolist() == expected


def test_rank_levels_ties_share_the_higher_rank():
    valid = np.array([True, True, True, False])
    assert palette.rank_levels(np.array([1 / 3, 1 / 3, 1 / 3, 0.0]), valid).tolist() == [3, 3, 3, -1]
    assert palette.rank_levels(np.array([0.2, 0.4, 0.4, 0.0]), valid).tolist() == [0, 3, 3, -1]


def test_rank_levels_batched_rows_are_independent():
    q = np.array([[0.7, 0.3], [0.3, 0.7], [1.0, 0.0]])
    valid = np.array([[True, True], [True, True], [True, False]])
    assert palette.rank_levels(q, valid).tolist() == [[3, 0], [0, 3], [3, -1]]


def test_rank_colours_are_distinct_from_the_body_colours():
    bodies = np.array([palette.EGO, palette.HIGHLIGHT, *palette.KIND_COLOURS, palette.ROAD], dtype=float)
    for c in palette.RANK_COLOURS.astype(float):
        assert np.min(np.abs(bodies - c).sum(axis=1)) > 90


def test_polyline_segments_join_consecutive_vertices():
    seg = geometry.polyline_segments(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]]), z=0.5)
    assert seg.shape == (2, 2, 3)
    np.testing.assert_array_equal(seg[1], [[1.0, 0.0, 0.5], [1.0, 2.0, 0.5]])
    assert geometry.polyline_segments(np.zeros((1, 2))).shape == (0, 2, 3)


def test_dotted_segments_cover_half_the_path():
    pts = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 6.0]])
    seg = geometry.dotted_segments(pts, dash=1.0, gap=1.0)
    lengths = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    assert len(seg) == 8
    assert lengths.sum() == pytest.approx(8.0, abs=0.3)
    # Every dash lies on the path.
    on_path = (np.abs(seg[..., 1]) < 1e-9) | (np.abs(seg[..., 0] - 10.0) < 1e-9)
    assert on_path.all()


def test_strip_mesh_faces_up_and_spans_the_width():
    pts = np.array([[0.0, 0.0], [5.0, 0.0], [10.0, 0.0]])
    verts, faces = geometry.strip_mesh(pts, 3.5)
    assert verts.shape == (6, 3) and faces.shape == (4, 3)
    np.testing.assert_allclose(np.unique(verts[:, 1]), [-1.75, 1.75])
    a, b, c = (verts[faces[:, i]] for i in range(3))
    normals_z = np.cross(b - a, c - a)[:, 2]
    assert (normals_z > 0).all()


def test_lane_edges_are_half_a_width_off_a_bent_centreline():
    pts = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    left, right = geometry.lane_edges(pts, 2.0)
    np.testing.assert_allclose(left[0], [0.0, 1.0])
    np.testing.assert_allclose(right[-1], [11.0, 10.0])
    np.testing.assert_allclose(np.linalg.norm(left - right, axis=1)[[0, 2]], 2.0)


def test_body_mesh_slopes_down_at_the_front():
    verts, faces = geometry.body_mesh()
    assert faces.max() < len(verts)
    front_top = verts[verts[:, 0] == 0.5, 2].max()
    back_top = verts[verts[:, 0] == -0.5, 2].max()
    assert front_top < back_top == 1.0


def test_yaw_quaternion_rotates_x_onto_the_heading():
    h = np.array([0.0, np.pi / 2, 2.0])
    q = geometry.yaw_quaternions(h)
    w, z = q[:, 0], q[:, 3]
    # Rotating (1, 0, 0) about z by the quaternion (w, 0, 0, z).
    x_rot = np.column_stack([w * w - z * z, 2 * w * z])
    np.testing.assert_allclose(x_rot, np.column_stack([np.cos(h), np.sin(h)]), atol=1e-12)

