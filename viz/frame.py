"""What the view shows at one decision, taken from an Episode, and the replay file.

A :class:`Frame` is the world at the moment of one decision (every exo-agent,
not only the observed ones), the planner's inputs (observation paths, belief
b, attention q) and its output (action, value), plus what the step then
scored. Frames are plain arrays, so the live view and a replay draw the same
thing.

Replay files are ``.npz`` archives of plain arrays (read with
``allow_pickle=False``) and one JSON string ``meta``: the map, route,
planner, seed and format version. Per-frame arrays are stacked along a
leading time axis T; the agents of all frames are concatenated, frame t
owning rows ``exo_start[t]:exo_start[t + 1]``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from sim2d import world as world_mod

FORMAT = "leader-viz-replay"
VERSION = 2
"""Version 2 added each agent's behaviour belief and proposal; version 1 files load with them empty."""
READABLE = (1, 2)

# Fields per exo-agent (ragged across frames), per frame (stacked), and the scalars.
_EXO_FIELDS = ("exo_id", "exo_kind", "exo_xy", "exo_heading", "exo_speed", "exo_length", "exo_width")
_OBS_FIELDS = ("obs_id", "obs_valid", "paths", "path_num_points", "path_valid", "belief", "q", "behaviour_belief",
               "behaviour_q")
_SINCE_V2 = ("behaviour_belief", "behaviour_q")
_SCALAR_FIELDS = ("t", "action", "value", "trials", "latency_s", "reward", "collisions", "speed_after")


@dataclass(frozen=True, eq=False)
class Frame:
    """The view's state at one decision. n agents in the world, N observed slots, M intentions, P points.

    Attributes:
        t: decision index (-1: the start, before any decision).
        ego: (8,) the ego vector at decision time (``sim2d.world.EGO_*``).
        exo_id, exo_kind: (n,) ids and kinds (0 car, 1 bike, 2 pedestrian) of all agents.
        exo_xy: (n, 2) [m]; exo_heading: (n,) [rad]; exo_speed: (n,) [m/s].
        exo_length, exo_width: (n,) bodies [m].
        obs_id: (N,) observed agent ids (-1 empty); obs_valid: (N,) bool.
        paths: (N, M, P, 2) float32 candidate paths of the observed agents [m].
        path_num_points: (N, M) points in use; path_valid: (N, M) bool.
        belief: (N, M) b; q: (N, M) attention (zeros at the start frame).
        behaviour_belief, behaviour_q: (N, B) each agent's belief over its behaviour towards the
            ego and the attention's proposal over it (:data:`leader.driving.model.BEHAVIOURS`:
            yields, inattentive, non-yielding), for planners that attend over behaviours; zeros
            for the others and at the start frame.
        action: 0 ACC, 1 CUR, 2 DEC (-1 at the start frame).
        value: the planner's V-hat; trials: search trials; latency_s: decision time [s].
        reward, collisions, speed_after: what the step scored, and the ego speed after it [m/s].
    """

    t: int
    ego: np.ndarray
    exo_id: np.ndarray
    exo_kind: np.ndarray
    exo_xy: np.ndarray
    exo_heading: np.ndarray
    exo_speed: np.ndarray
    exo_length: np.ndarray
    exo_width: np.ndarray
    obs_id: np.ndarray
    obs_valid: np.ndarray
    paths: np.ndarray
    path_num_points: np.ndarray
    path_valid: np.ndarray
    belief: np.ndarray
    q: np.ndarray
    behaviour_belief: np.ndarray
    behaviour_q: np.ndarray
    action: int = -1
    value: float = 0.0
    trials: int = 0
    latency_s: float = 0.0
    reward: float = 0.0
    collisions: int = 0
    speed_after: float = 0.0

    @property
    def ego_xy(self) -> np.ndarray:
        return self.ego[[world_mod.EGO_X, world_mod.EGO_Y]]

    @property
    def is_decision(self) -> bool:
        return self.action >= 0

    @property
    def has_behaviours(self) -> bool:
        """Whether the planner attended over the agents' behaviours at this decision."""
        return bool(self.behaviour_q.any())

    def observed_slot(self, agent_id: int) -> int:
        """The observation slot of ``agent_id``, or -1 if it is not observed."""
        hit = np.flatnonzero(self.obs_valid & (self.obs_id == agent_id))
        return int(hit[0]) if len(hit) else -1


def world_part(state: world_mod.WorldState) -> dict:
    """The ego and every valid exo-agent of a world state, copied."""
    exo = state.exo
    v = np.flatnonzero(exo.valid)
    return dict(ego=np.array(state.ego, dtype=np.float64), exo_id=exo.agent_id[v].astype(np.int64),
                exo_kind=exo.kind[v].astype(np.int64), exo_xy=exo.xy[v].astype(np.float64),
                exo_heading=exo.heading[v].astype(np.float64), exo_speed=exo.speed[v].astype(np.float64),
                exo_length=exo.length[v].astype(np.float64), exo_width=exo.width[v].astype(np.float64))


def _no_behaviours(num_slots: int) -> np.ndarray:
    from leader.driving.model import NUM_BEHAVIOURS

    return np.zeros((num_slots, NUM_BEHAVIOURS))


def start_frame(episode) -> Frame:
    """The frame of an episode's current state before its next decision (no attention yet)."""
    z = episode.observe()
    zeros = np.zeros(z.path_valid.shape)
    return Frame(t=-1, **world_part(episode.state), obs_id=z.exo_id.copy(), obs_valid=z.exo_valid.copy(),
                 paths=z.paths.astype(np.float32), path_num_points=z.path_num_points.astype(np.int64),
                 path_valid=z.path_valid & z.exo_valid[:, None], belief=zeros, q=zeros.copy(),
                 behaviour_belief=_no_behaviours(z.num_slots), behaviour_q=_no_behaviours(z.num_slots))


def step_frame(episode) -> Frame:
    """Take one decision of ``episode`` and return its frame (the world as the planner saw it)."""
    world = world_part(episode.state)
    rec = episode.step()
    z = rec.obs
    if rec.behaviour is None:
        b_beh, q_beh = _no_behaviours(z.num_slots), _no_behaviours(z.num_slots)
    else:
        b_beh, q_beh = (np.array(a, dtype=np.float64) for a in rec.behaviour)
    return Frame(t=rec.t, **world, obs_id=z.exo_id.copy(), obs_valid=z.exo_valid.copy(),
                 paths=z.paths.astype(np.float32), path_num_points=z.path_num_points.astype(np.int64),
                 path_valid=z.path_valid & z.exo_valid[:, None], belief=np.array(rec.belief, dtype=np.float64),
                 q=np.array(rec.q, dtype=np.float64), behaviour_belief=b_beh, behaviour_q=q_beh,
                 action=rec.action, value=rec.value, trials=rec.trials,
                 latency_s=rec.latency_s, reward=rec.reward, collisions=rec.collisions, speed_after=rec.speed)


@dataclass(frozen=True, eq=False)
class Replay:
    """A recorded episode: its frames, the ego's route (R, 2) and the meta data."""

    frames: list[Frame]
    route: np.ndarray
    meta: dict


def save_replay(path: str | os.PathLike, frames: list[Frame], route: np.ndarray, meta: dict) -> Path:
    """Write decision frames to an ``.npz`` replay file (atomically) and return its path.

    Args:
        frames: the frames, in order; start frames (t = -1) are left out.
        route: (R, 2) the ego's reference path [m].
        meta: JSON-serialisable description (map, route, planner, seed, ...).
    """
    frames = [f for f in frames if f.is_decision]
    if not frames:
        raise ValueError("nothing to save: no decision was recorded")
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_name(path.name + ".npz")
    counts = np.array([len(f.exo_id) for f in frames], dtype=np.int64)
    arrays = {"exo_start": np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
              "ego": np.stack([f.ego for f in frames]), "route": np.asarray(route, dtype=np.float64)}
    for name in _EXO_FIELDS:
        arrays[name] = np.concatenate([getattr(f, name) for f in frames])
    for name in _OBS_FIELDS:
        arrays[name] = np.stack([getattr(f, name) for f in frames])
    for name in _SCALAR_FIELDS:
        arrays[name] = np.array([getattr(f, name) for f in frames])
    header = dict(meta, format=FORMAT, version=VERSION, num_frames=len(frames))
    arrays["meta"] = np.array(json.dumps(header, sort_keys=True))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)
    return path


def load_replay(path: str | os.PathLike) -> Replay:
    """Read a replay file written by :func:`save_replay` (no pickle)."""
    with np.load(path, allow_pickle=False) as data:
        meta = json.loads(str(data["meta"]))
        if meta.get("format") != FORMAT or meta.get("version") not in READABLE:
            raise ValueError(f"{path}: not a {FORMAT} file of version {', '.join(map(str, READABLE))}")
        arrays = {k: data[k] for k in data.files}
    if meta["version"] == 1:  # before the behaviours: none recorded
        from leader.driving.model import NUM_BEHAVIOURS

        empty = np.zeros(arrays["obs_id"].shape + (NUM_BEHAVIOURS,))
        arrays.update({name: empty for name in _SINCE_V2})
    start = arrays["exo_start"]
    names = {f.name for f in fields(Frame)}
    frames = []
    for t in range(int(meta["num_frames"])):
        kw = {name: arrays[name][start[t]:start[t + 1]] for name in _EXO_FIELDS}
        kw.update({name: arrays[name][t] for name in _OBS_FIELDS})
        for name in _SCALAR_FIELDS:
            value = arrays[name][t]
            kw[name] = int(value) if np.issubdtype(value.dtype, np.integer) else float(value)
        kw["ego"] = arrays["ego"][t]
        assert set(kw) == names
        frames.append(Frame(**kw))
    return Replay(frames=frames, route=arrays["route"], meta=meta)
