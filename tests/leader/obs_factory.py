"""Hand-built observations for the leader tests."""

from __future__ import annotations

import numpy as np

from leader.observation import CAR, DrivingObs


def line(p0, p1, num=41):
    t = np.linspace(0.0, 1.0, num)[:, None]
    return (1 - t) * np.asarray(p0, float) + t * np.asarray(p1, float)


def make_obs(agents, num_slots=4, num_intentions=3, points=41, ego_speed=5.0):
    """An ego at the origin heading +x on a 100 m straight path, and agents.

    Args:
        agents: list of (xy, heading, speed, [path point arrays]) per agent.
    """
    n, m, p = num_slots, num_intentions, points
    paths = np.zeros((n, m, p, 2))
    num_pts = np.ones((n, m), dtype=np.int64)
    valid = np.zeros((n, m), bool)
    exo_valid = np.zeros(n, bool)
    xy = np.zeros((n, 2))
    heading = np.zeros(n)
    speed = np.zeros(n)
    for k, (a_xy, a_h, a_v, a_paths) in enumerate(agents):
        exo_valid[k] = True
        xy[k], heading[k], speed[k] = a_xy, a_h, a_v
        for j, pts in enumerate(a_paths):
            paths[k, j, : len(pts)] = pts
            paths[k, j, len(pts):] = pts[-1]
            num_pts[k, j] = len(pts)
            valid[k, j] = True
    return DrivingObs(
        ego_xy=np.zeros(2), ego_heading=0.0, ego_speed=ego_speed, ego_length=4.0, ego_width=2.0,
        ego_path=line((0, 0), (100, 0), 101), ego_s=0.0,
        exo_valid=exo_valid, exo_id=np.where(exo_valid, np.arange(n), -1),
        exo_xy=xy, exo_heading=heading, exo_speed=speed,
        exo_length=np.full(n, 4.0), exo_width=np.full(n, 2.0), exo_type=np.full(n, CAR),
        paths=paths, path_num_points=num_pts, path_valid=valid, path_s=np.zeros((n, m)),
        path_version=np.zeros(n, dtype=np.int64),
    )
