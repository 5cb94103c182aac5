"""Driving metrics of the paper's evaluation (section 6), for every planner and command.

One episode gives one :class:`EpisodeMetrics`; a set of episodes is summarised
as mean and two standard deviations of the mean (the paper's error bars).

Collisions are counted twice: all of them (the paper's collision rate), and
those at the ego's fault (:func:`at_fault`), as driving benchmarks such as
nuPlan's at-fault collision metric count them. A collision counts against the
ego unless the ego was (nearly) stopped and was struck, or was struck from
behind or from the side by an agent that closed on it. What the agent attends
to (whether it sees the ego, whether it yields) decides nothing: an ego that
drives into an inattentive agent ahead is at fault all the same.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

# Action indices shared by the driving model and the metrics.
ACC, CUR, DEC = 0, 1, 2

FACES = ("front", "left", "right", "rear")
"""The faces of the ego's box a contact can lie beyond (:func:`contact_face`)."""
STOPPED_SPEED = 0.5
"""[m/s] An ego slower than this at a collision (its speed after the step) was (nearly) standing."""
EGO_SHARE = 0.5
"""[1] The ego closed on an agent when its own motion over the step closed more than this share of
the gap the two motions closed together (0.5: more than the agent's own motion did)."""


def contact_face(ego_xy, ego_heading: float, ego_length: float, ego_width: float, agent_xy) -> tuple[float, str]:
    """Where a point lies around the ego's box: its bearing in the ego frame and the face it is beyond.

    Args:
        ego_xy: (2,) the ego box's centre [m].
        ego_heading: [rad].
        ego_length, ego_width: the ego's box [m].
        agent_xy: (2,) the other agent's centre [m].

    Returns:
        ``(bearing_deg, face)``: the bearing of ``agent_xy`` from the ego's
        centre, relative to its heading, in (-180, 180] degrees (0 straight
        ahead, positive to the left); and the face of the box whose outward
        distance to the point is the largest: ``front`` or ``rear`` when the
        point is farther beyond the half length than beyond the half width,
        else ``left`` or ``right``. (Of two separated boxes this is the face
        the other one comes from.)
    """
    dx, dy = float(agent_xy[0]) - float(ego_xy[0]), float(agent_xy[1]) - float(ego_xy[1])
    c, s = math.cos(ego_heading), math.sin(ego_heading)
    along, across = c * dx + s * dy, -s * dx + c * dy
    bearing = math.degrees(math.atan2(across, along))
    if abs(along) - 0.5 * ego_length >= abs(across) - 0.5 * ego_width:
        face = "front" if along >= 0.0 else "rear"
    else:
        face = "left" if across > 0.0 else "right"
    return bearing, face


def ego_closed(ego_closes: float, agent_closes: float) -> bool:
    """Whether the ego's own motion closed the gap to an agent (more than :data:`EGO_SHARE` of it).

    Args:
        ego_closes: how much of the box gap the ego's motion over the step closed, the agent held
            where it was [m] (< 0: the ego's motion opened it).
        agent_closes: the same for the agent's motion, the ego held [m].

    ``(1 - EGO_SHARE) * ego_closes > EGO_SHARE * agent_closes``: with both
    positive, the ego's share of their sum is above :data:`EGO_SHARE`; an
    ego that closed while the agent opened always closed it, and one that
    opened it while the agent closed never did.
    """
    return (1.0 - EGO_SHARE) * ego_closes > EGO_SHARE * agent_closes


def at_fault(ego_speed: float, face: str, ego_closes: float, agent_closes: float) -> bool:
    """Whether one collision counts against the ego.

    Args:
        ego_speed: the ego's speed at the contact, after the step [m/s].
        face: the face of the ego's box the agent came from (:func:`contact_face`, in :data:`FACES`),
            taken just before the step.
        ego_closes, agent_closes: how much of the gap each one's own motion over the step closed,
            the other held [m] (:func:`ego_closed`).

    The ego is at fault when its own motion closed the gap (:func:`ego_closed`:
    driving into a slower agent ahead, sweeping into one at its side), or
    when it was moving (at least :data:`STOPPED_SPEED`) and the contact is at
    its front. It is not at fault when the agent closed on it at its rear or
    side (rear-ended, side-struck), or at any face while it stood (under
    :data:`STOPPED_SPEED`).
    """
    if face not in FACES:
        raise ValueError(f"face is one of {FACES}, not {face!r}")
    return ego_closed(ego_closes, agent_closes) or (face == "front" and ego_speed >= STOPPED_SPEED)


@dataclass(frozen=True)
class EpisodeMetrics:
    """What one episode scored.

    Attributes:
        steps: decisions taken.
        reward: cumulative (undiscounted) reward of the episode.
        collisions: collision events (a new contact between the ego and an exo-agent).
        collisions_per_1000_steps: collisions * 1000 / steps (the paper's collision rate).
        at_fault_collisions: those of the collisions that count against the ego (:func:`at_fault`);
            None where the episode did not classify its collisions.
        at_fault_per_1000_steps: at_fault_collisions * 1000 / steps; None likewise.
        distance_m: distance the ego travelled [m].
        smoothness: steps / number of DEC actions (the paper's "reverse of the
            number of decelerations", normalised by episode length; an episode
            without DEC counts as one DEC so that the figure stays finite).
        mean_speed: mean ego speed over the steps [m/s].
        latency_mean_s: mean decision time [s].
        latency_p99_s: 99th percentile of the decision time [s].
    """

    steps: int
    reward: float
    collisions: int
    collisions_per_1000_steps: float
    at_fault_collisions: int | None
    at_fault_per_1000_steps: float | None
    distance_m: float
    smoothness: float
    mean_speed: float
    latency_mean_s: float
    latency_p99_s: float

    def to_dict(self) -> dict:
        return asdict(self)


def episode_metrics(actions, rewards, speeds, positions, collisions, latencies,
                    at_fault_collisions=None) -> EpisodeMetrics:
    """Metrics of one episode from its per-step record.

    Args:
        actions: (T,) actions taken (ACC = 0, CUR = 1, DEC = 2).
        rewards: (T,) reward of each step.
        speeds: (T,) ego speed after each step [m/s].
        positions: (T + 1, 2) ego position before the first and after every step [m].
        collisions: (T,) number of new collisions at each step (or booleans).
        latencies: (T,) decision time of each step [s].
        at_fault_collisions: (T,) how many of each step's new collisions count against the ego
            (:func:`at_fault`), or None where they were not classified (the at-fault fields are None).
    """
    actions = np.asarray(actions, dtype=np.int64)
    steps = len(actions)
    if steps == 0:
        raise ValueError("an episode needs at least one step")
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    checked = [("rewards", rewards), ("speeds", speeds), ("collisions", collisions), ("latencies", latencies)]
    if at_fault_collisions is not None:
        checked.append(("at_fault_collisions", at_fault_collisions))
    for name, arr in checked:
        if len(arr) != steps:
            raise ValueError(f"{name} has {len(arr)} entries for {steps} actions")
    if len(positions) != steps + 1:
        raise ValueError(f"positions has {len(positions)} rows, expected steps + 1 = {steps + 1}")
    lat = np.asarray(latencies, dtype=np.float64)
    collisions = np.asarray(collisions, dtype=np.int64)
    num_collisions = int(collisions.sum())
    num_at_fault = None
    if at_fault_collisions is not None:
        fault = np.asarray(at_fault_collisions, dtype=np.int64)
        if np.any(fault < 0) or np.any(fault > collisions):
            raise ValueError("a step has more at-fault collisions than collisions, or fewer than none")
        num_at_fault = int(fault.sum())
    return EpisodeMetrics(
        steps=steps,
        reward=float(np.sum(rewards)),
        collisions=num_collisions,
        collisions_per_1000_steps=1000.0 * num_collisions / steps,
        at_fault_collisions=num_at_fault,
        at_fault_per_1000_steps=None if num_at_fault is None else 1000.0 * num_at_fault / steps,
        distance_m=float(np.hypot(*np.diff(positions, axis=0).T).sum()),
        smoothness=steps / max(int(np.sum(actions == DEC)), 1),
        mean_speed=float(np.mean(speeds)),
        latency_mean_s=float(lat.mean()),
        latency_p99_s=float(np.percentile(lat, 99)),
    )


METRIC_NAMES = tuple(f.name for f in fields(EpisodeMetrics))
OPTIONAL_NAMES = ("at_fault_collisions", "at_fault_per_1000_steps")
"""Metrics an episode may lack: None in its metrics, or absent from a run log's older rows."""


def has_all(rows: list[dict], name: str) -> bool:
    """Whether every row holds a value of metric ``name`` (an optional one may be None or absent)."""
    return all(r.get(name) is not None for r in rows)


def summarise(episodes: list[EpisodeMetrics] | list[dict]) -> dict:
    """Mean and two standard deviations of the mean of every metric over episodes.

    Returns:
        ``{"episodes": n, "any_collision_share": ..., NAME: mean, NAME + "_2sem": ...}``;
        the collision rates are also given pooled over all steps
        (``collisions_per_1000_steps_pooled``, ``at_fault_per_1000_steps_pooled``). An optional
        metric (:data:`OPTIONAL_NAMES`) that some episode lacks is None, with its 2 SEM and its
        pooled rate: a figure over part of the episodes would not compare with the others.
    """
    rows = [e.to_dict() if isinstance(e, EpisodeMetrics) else dict(e) for e in episodes]
    n = len(rows)
    if n == 0:
        raise ValueError("no episodes to summarise")
    out: dict = {"episodes": n}
    for name in METRIC_NAMES:
        if name in OPTIONAL_NAMES and not has_all(rows, name):
            out[name] = out[name + "_2sem"] = None
            continue
        x = np.array([r[name] for r in rows], dtype=np.float64)
        out[name] = float(x.mean())
        out[name + "_2sem"] = float(2.0 * x.std(ddof=1) / math.sqrt(n)) if n > 1 else float("nan")
    hit = np.array([r["collisions"] > 0 for r in rows], dtype=np.float64)
    out["any_collision_share"] = float(hit.mean())
    out["any_collision_share_2sem"] = float(2.0 * hit.std(ddof=1) / math.sqrt(n)) if n > 1 else float("nan")
    total_steps = sum(r["steps"] for r in rows)
    out["collisions_per_1000_steps_pooled"] = 1000.0 * sum(r["collisions"] for r in rows) / total_steps
    out["at_fault_per_1000_steps_pooled"] = (1000.0 * sum(r["at_fault_collisions"] for r in rows) / total_steps
                                             if has_all(rows, "at_fault_collisions") else None)
    return out
