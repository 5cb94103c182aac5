"""Colours of the view, and the attention-rank colouring of intention paths.

An agent's intentions are coloured by the rank of their attention q among its
valid intentions: green, yellow, red, purple from the least to the most
attended (the paper's Figure 4). Ties share the higher rank, so equal
attention everywhere (DESPOT-Uniform) paints every path the top colour.
"""

from __future__ import annotations

import numpy as np

# Attention ranks, low to high [RGB 0-255].
GREEN = (40, 200, 60)
YELLOW = (250, 215, 0)
RED = (230, 30, 30)
PURPLE = (150, 40, 220)
RANK_COLOURS = np.array([GREEN, YELLOW, RED, PURPLE], dtype=np.uint8)
RANK_NAMES = ("green", "yellow", "red", "purple")
# The other agents' most-attended intention: the top rank, paled.
MOST_ATTENDED = (205, 170, 240)

EGO = (0, 210, 210)
HIGHLIGHT = (30, 90, 255)
CAR = (175, 175, 180)
BIKE = (185, 125, 70)
PEDESTRIAN = (250, 160, 200)
KIND_COLOURS = np.array([CAR, BIKE, PEDESTRIAN], dtype=np.uint8)
KIND_NAMES = ("car", "bike", "pedestrian")

ROAD = (70, 72, 78)
LANE_EDGE = (225, 225, 225)
CENTRELINE = (140, 140, 150)
JUNCTION_CENTRELINE = (235, 150, 60)
BACKGROUND_GRID = (40, 40, 40)


def rank_levels(q: np.ndarray, valid: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Colour level (0 green .. 3 purple) of every intention from its attention rank.

    Args:
        q: (..., M) attention.
        valid: (..., M) bool, which intentions exist.
        tol: values closer than this count as tied.

    Returns:
        (..., M) int64 levels; -1 on invalid intentions. With K valid
        intentions, the one ranked r of K (0 the least attended, ties taking
        the higher rank) gets level round(3 r / (K - 1)); a lone intention is
        level 3.
    """
    q = np.asarray(q, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    qv = np.where(valid, q, np.inf)
    # rank = how many valid others lie at or below q_i (ties take the higher rank).
    below = (qv[..., None, :] <= qv[..., :, None] + tol) & valid[..., None, :]
    rank = below.sum(axis=-1) - 1
    k = valid.sum(axis=-1, keepdims=True)
    level = np.where(k > 1, np.rint(3.0 * rank / np.maximum(k - 1, 1)), 3).astype(np.int64)
    return np.where(valid, np.clip(level, 0, 3), -1)


def for_lines(rgb) -> np.ndarray:
    """Vertex colours for viser's line segments, so that they show as ``rgb`` (uint8, any shape (..., 3)).

    The browser takes line vertex colours as linear light and encodes its
    output as sRGB, which would show every colour paler than asked; handing it
    the sRGB-decoded value undoes that.
    """
    c = np.asarray(rgb, dtype=np.float64) / 255.0
    linear = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return np.rint(255.0 * linear).astype(np.uint8)
