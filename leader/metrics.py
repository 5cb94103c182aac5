"""Driving metrics of the paper's evaluation (section 6), for every planner and command.

One episode gives one :class:`EpisodeMetrics`; a set of episodes is summarised
as mean and two standard deviations of the mean (the paper's error bars).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

# Action indices shared by the driving model and the metrics.
ACC, CUR, DEC = 0, 1, 2


@dataclass(frozen=True)
class EpisodeMetrics:
    """What one episode scored.

    Attributes:
        steps: decisions taken.
        reward: cumulative (undiscounted) reward of the episode.
        collisions: collision events (a new contact between the ego and an exo-agent).
        collisions_per_1000_steps: collisions * 1000 / steps (the paper's collision rate).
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
    distance_m: float
    smoothness: float
    mean_speed: float
    latency_mean_s: float
    latency_p99_s: float

    def to_dict(self) -> dict:
        return asdict(self)


def episode_metrics(actions, rewards, speeds, positions, collisions, latencies) -> EpisodeMetrics:
    """Metrics of one episode from its per-step record.

    Args:
        actions: (T,) actions taken (ACC = 0, CUR = 1, DEC = 2).
        rewards: (T,) reward of each step.
        speeds: (T,) ego speed after each step [m/s].
        positions: (T + 1, 2) ego position before the first and after every step [m].
        collisions: (T,) number of new collisions at each step (or booleans).
        latencies: (T,) decision time of each step [s].
    """
    actions = np.asarray(actions, dtype=np.int64)
    steps = len(actions)
    if steps == 0:
        raise ValueError("an episode needs at least one step")
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    for name, arr in (("rewards", rewards), ("speeds", speeds), ("collisions", collisions),
                      ("latencies", latencies)):
        if len(arr) != steps:
            raise ValueError(f"{name} has {len(arr)} entries for {steps} actions")
    if len(positions) != steps + 1:
        raise ValueError(f"positions has {len(positions)} rows, expected steps + 1 = {steps + 1}")
    lat = np.asarray(latencies, dtype=np.float64)
    num_collisions = int(np.asarray(collisions, dtype=np.int64).sum())
    return EpisodeMetrics(
        steps=steps,
        reward=float(np.sum(rewards)),
        collisions=num_collisions,
        collisions_per_1000_steps=1000.0 * num_collisions / steps,
        distance_m=float(np.hypot(*np.diff(positions, axis=0).T).sum()),
        smoothness=steps / max(int(np.sum(actions == DEC)), 1),
        mean_speed=float(np.mean(speeds)),
        latency_mean_s=float(lat.mean()),
        latency_p99_s=float(np.percentile(lat, 99)),
    )


METRIC_NAMES = tuple(f.name for f in fields(EpisodeMetrics))


def summarise(episodes: list[EpisodeMetrics] | list[dict]) -> dict:
    """Mean and two standard deviations of the mean of every metric over episodes.

    Returns:
        ``{"episodes": n, "any_collision_share": ..., NAME: mean, NAME + "_2sem": ...}``;
        the collision rate is also given pooled over all steps
        (``collisions_per_1000_steps_pooled``).
    """
    rows = [e.to_dict() if isinstance(e, EpisodeMetrics) else dict(e) for e in episodes]
    n = len(rows)
    if n == 0:
        raise ValueError("no episodes to summarise")
    out: dict = {"episodes": n}
    for name in METRIC_NAMES:
        x = np.array([r[name] for r in rows], dtype=np.float64)
        out[name] = float(x.mean())
        out[name + "_2sem"] = float(2.0 * x.std(ddof=1) / math.sqrt(n)) if n > 1 else float("nan")
    hit = np.array([r["collisions"] > 0 for r in rows], dtype=np.float64)
    out["any_collision_share"] = float(hit.mean())
    out["any_collision_share_2sem"] = float(2.0 * hit.std(ddof=1) / math.sqrt(n)) if n > 1 else float("nan")
    total_steps = sum(r["steps"] for r in rows)
    out["collisions_per_1000_steps_pooled"] = 1000.0 * sum(r["collisions"] for r in rows) / total_steps
    return out
