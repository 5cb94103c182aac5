"""Hand-rigged episodes for the leader tests: a planner that takes given actions, a car stopped on the route."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np


class Forced:
    """A stand-in planner that takes the actions it is given (and predicts as the real one does)."""

    def __init__(self, planner, actions):
        self.planner, self.actions = planner, list(actions)

    def plan(self, obs, belief, q, rng):
        return SimpleNamespace(action=self.actions.pop(0), value=0.0, trials=0)

    def predict(self, obs, action):
        return self.planner.predict(obs, action)


def stopped_car_ahead(ep, s_car):
    """Put the episode's one car, stopped for good, on the ego's route ``s_car`` metres ahead.

    Stopped for good: it wants no speed and does not attend to the ego, so it stays where it is even
    when the ego closes in from behind (an attentive one would pull away from it)."""
    st = ep.state
    exo = st.exo
    i = int(np.flatnonzero(exo.valid)[0])
    k = int(s_car / ep.config.sim.ds)
    p = exo.cand_points.shape[2]
    exo.cand_points[i] = np.nan
    exo.cand_n[i] = 0
    exo.cand_points[i, 0] = st.route[k:k + p]
    exo.cand_n[i, 0] = p
    exo.cand_prob[i] = 0.0
    exo.cand_prob[i, 0] = 1.0
    exo.cand_version[i] += 1
    exo.intent[i] = 0
    exo.progress[i] = 0.0
    exo.xy[i] = st.route[k]
    d = st.route[k + 1] - st.route[k]
    exo.heading[i] = np.arctan2(d[1], d[0])
    exo.speed[i] = 0.0
    exo.pref_speed[i] = 0.0
    exo.sees_ego[i] = False
    return i


def magic_decision(steps: int = 30):
    """A busy decision: magic's route train-0 after ``steps`` steps of a standing ego (20 agents observed
    at 30). Returns the simulator and the observation."""
    from leader.driving.observe import observe
    from sim2d import world as world_mod
    from sim2d.scene import project_scene

    scene = project_scene("magic")
    route = scene.route(0, "train")
    sim = world_mod.Simulator(scene.lane_graph(), world_mod.SimConfig(), scene.crowd_for(route))
    streams = world_mod.make_streams(1)
    state = sim.reset(scene.route_path(route), streams)
    for _ in range(steps):
        sim.step_inplace(state, 0.0, streams)
    return sim, observe(state, sim.config.ds)
