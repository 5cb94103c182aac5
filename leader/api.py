"""The project from Python (a notebook): load a scene, run an episode with a named planner, read its metrics,
or step the world yourself.

    from leader import api

    scene = api.load_scene("magic")                        # a project scene, or a scene file: "my.toml"
    metrics = api.run_episode(scene, "ttc", steps=30, trials=20)
    metrics.collisions, metrics.to_dict()                  # leader.metrics.EpisodeMetrics

    episode = api.episode(scene, "uniform", route="train-1", steps=10, trials=20)
    while not episode.done:
        record = episode.step()                            # one decision: belief, attention, search, world step
        record.speed, record.q                             # leader.driving.loop.StepRecord

    world = api.world(scene)                               # no planner: your own accelerations
    world.step(1.0)                                        # [m/s^2] for one control step
    world.ego_xy, world.ego_speed, world.observe()

``run_episode(scene, planner, route, split, seed, steps, trials, behaviours=...)``
gives the same figures as ``leader drive --map ... --route ... --split ...
--planner ... --seed ... --steps ... --trials ... --behaviours ...``: a planner
is its attention over intentions (``uniform``, ``ttc``, ``belief``, ``leader``)
and its proposal over behaviours (``none``, ``belief``, ...; by default the
planner's own), and both default to ``leader drive``'s.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from leader import attention as attention_mod
from leader.driving.loop import DriveConfig, Episode, WorldLoop
from leader.metrics import EpisodeMetrics
from sim2d import world as world_mod
from sim2d.scene import Route, Scene, resolve_scene

__all__ = ["World", "behaviours", "drive_config", "episode", "load_scene", "planners", "route_of", "run_episode",
           "world"]


def load_scene(name_or_path: str | os.PathLike) -> Scene:
    """A project scene by name (``magic``) or a scene file (``my.toml``, from ``leader maps scene``).

    Raises:
        MapError: an unknown name, or a missing or malformed file.
    """
    return resolve_scene(name_or_path)


def planners() -> tuple[str, ...]:
    """The planner names :func:`episode` takes (``uniform``, ``ttc``, ``belief``, ``leader``)."""
    return attention_mod.attention_names()


def behaviours() -> tuple[str, ...]:
    """The behaviour proposals :func:`episode` takes (``none``, ``belief``, ...); which planner takes which:
    :func:`leader.attention.behaviours_help`."""
    return attention_mod.behaviour_names()


def route_of(scene: Scene, route: int | str = 0, split: str = "train") -> Route:
    """A route of ``scene``: by position within ``split`` (an int, or a string of digits), else by name."""
    if isinstance(route, str) and route.isdigit():
        route = int(route)
    return scene.route(route, split if isinstance(route, int) else None)


def drive_config(steps: int | None = None, trials: int | None = None,
                 time_per_move: float | None = None, searches: int | None = None) -> DriveConfig:
    """:class:`DriveConfig` with an episode cap of ``steps`` decisions and a budget of ``trials`` per decision
    (or ``time_per_move`` seconds), planned by ``searches`` independent searches side by side
    (:attr:`leader.despot.config.PlannerConfig.searches`); what is not given stays the default."""
    config = DriveConfig()
    if searches is not None:
        config = config.with_searches(searches)
    if steps is not None:
        config = dataclasses.replace(config, max_steps=int(steps))
    if trials is not None and time_per_move is not None:
        raise ValueError("give trials or time_per_move, not both")
    if trials is not None:
        config = config.with_trials(trials)
    elif time_per_move is not None:
        config = config.with_time(time_per_move)
    return config


def episode(scene: Scene | str, planner: str = attention_mod.DEFAULT_PLANNER, route: int | str = 0,
            split: str = "train", seed: int = 1, steps: int | None = None, trials: int | None = None,
            time_per_move: float | None = None, checkpoint: str | None = None,
            behaviours: str | None = None) -> Episode:
    """An episode ready to step: ``.step()`` makes one decision, ``.done`` says when it ended.

    Args:
        scene: a scene, or a name or file for :func:`load_scene`.
        planner: one of :func:`planners` (default: ``leader drive``'s, the best measured so far).
        route: see :func:`route_of`.
        seed: the episode seed (the world's and the planner's streams, and the attention's).
        steps: the episode's cap in decisions (3 per second).
        trials: IS-DESPOT trials per decision (a budget that does not depend on the machine).
        time_per_move: or a wall-clock budget per decision [s].
        checkpoint: the LEADER checkpoint for ``planner="leader"`` (default: the shipped one).
        behaviours: one of :func:`behaviours`; None: the planner's own (``belief`` for ``belief`` and
            ``leader``, ``none`` for the others: :data:`leader.attention.DEFAULT_BEHAVIOURS`).

    Raises:
        ValueError: an unknown planner or behaviours, or a pair that is no planner (the message lists the
            valid ones).
    """
    scene = scene if isinstance(scene, Scene) else load_scene(scene)
    chosen = route_of(scene, route, split)
    name = attention_mod.resolve(planner, behaviours)
    attention = attention_mod.make_attention(name, seed=seed, checkpoint=checkpoint)
    return Episode(scene, chosen, attention, drive_config(steps, trials, time_per_move), seed=seed)


def run_episode(scene: Scene | str, planner: str = attention_mod.DEFAULT_PLANNER, route: int | str = 0,
                split: str = "train", seed: int = 1, steps: int | None = None, trials: int | None = None,
                time_per_move: float | None = None, checkpoint: str | None = None,
                behaviours: str | None = None) -> EpisodeMetrics:
    """Drive one episode to its end (goal or ``steps``) and return its metrics; arguments as :func:`episode`."""
    return episode(scene, planner, route, split, seed, steps, trials, time_per_move, checkpoint, behaviours).run()


class World(WorldLoop):
    """The simulator on one route, stepped with your own ego accelerations (no planner).

    The closed loop's world side (:class:`leader.driving.loop.WorldLoop`:
    ``scene``, ``route``, ``sim``, ``state``, ``streams``, ``done``, the
    collisions of each step through :meth:`advance`), with a step that
    returns the state.
    """

    def step(self, ego_accel: float) -> world_mod.WorldState:
        """One control step (1/3 s) with the ego accelerating at ``ego_accel`` [m/s^2]; the new state."""
        if not np.isfinite(ego_accel):
            raise ValueError(f"ego_accel must be finite [m/s^2], not {ego_accel!r}")
        self.advance(float(ego_accel))
        return self.state

    @property
    def ego_speed(self) -> float:
        """The ego's speed [m/s]."""
        return float(self.state.ego[world_mod.EGO_SPEED])


def world(scene: Scene | str, route: int | str = 0, split: str = "train", seed: int = 1,
          steps: int | None = None) -> World:
    """The world of ``scene``'s route, seeded as :func:`episode` seeds it, to step yourself.

    It ends (``done``; a further step raises) at the route's goal or after
    ``steps`` steps (default: ``DriveConfig``'s ``max_steps``).
    """
    scene = scene if isinstance(scene, Scene) else load_scene(scene)
    config = DriveConfig() if steps is None else DriveConfig(max_steps=int(steps))
    return World(scene, route_of(scene, route, split), config, seed)
