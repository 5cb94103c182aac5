"""The driving model's rollouts: the full model's are the search's own loop; the light ones
step a crowd whose agents avoid the ego and no one else."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from leader.attention import UniformAttention
from leader.driving import model as dm
from leader.driving.loop import DriveConfig, planner_for
from leader.driving.planner import LEADER_PLANNER, DrivingPlanner
from leader.evaluation import protocol
from scene_factory import magic_decision

DISCOUNT = LEADER_PLANNER.discount


@pytest.fixture(scope="module")
def magic():
    """A decision on magic 30 steps in: 20 agents, several of them near each other."""
    sim, z = magic_decision()
    return sim, z, UniformAttention()(None, z)


def scenarios(sim, z, b, *, noise=True, light=False):
    planner = DrivingPlanner(sim, dataclasses.replace(LEADER_PLANNER, time_per_move=None, max_trials=10),
                             noise=noise, light_rollouts=light)
    rng = np.random.default_rng(4)
    states, _ = planner.start_states(z, b, b, rng)
    depth = LEADER_PLANNER.rollout_depth
    return planner.model_data(z), states, rng.random((len(states), depth + 3)), rng.random((len(states), depth + 3))


def stepped(row, depth, rand, prand, data, rollout_depth):
    """The search's own rollout loop, in Python over the model's step and policy."""
    value, scale = 0.0, 1.0
    for t in range(rollout_depth):
        col = depth + t
        action = dm.default_action(row, col, prand[col], data)
        reward, _, terminal = dm.step(row, action, rand[col], data)
        value += scale * reward
        scale *= DISCOUNT
        if terminal:
            return value, t + 1
    return value, rollout_depth


def test_the_full_models_rollout_is_the_stepped_policy_bit_for_bit(magic):
    data, states, rand, prand = scenarios(*magic)
    assert not data.inputs.params.light_rollouts
    for k, start in enumerate(states):
        for depth, rollout_depth in ((0, 20), (2, 20), (1, 3), (0, 0)):
            got_row, want_row = start.copy(), start.copy()
            got = dm.rollout(got_row, depth, rand[k], prand[k], data, DISCOUNT, rollout_depth)
            want = stepped(want_row, depth, rand[k], prand[k], data, rollout_depth)
            assert got == want
            assert np.array_equal(got_row, want_row)


def alone_with_the_ego(row, action, rand, data):
    """Twin of the light step: every agent stepped by the full model as the only agent in the world
    (no noise, so that no agent's draw depends on the others'). Returns the next row and whether
    any agent struck the ego."""
    out = row.copy()
    struck = False
    for i in np.flatnonzero(data.inputs.valid):
        only = np.zeros_like(data.inputs.valid)
        only[i] = True
        one = data._replace(inputs=data.inputs._replace(valid=only))
        r = row.copy()
        _, _, hit = dm.step(r, action, rand, one)
        struck |= hit
        b = dm.EXO_START + i * dm.EXO_DIM
        out[b:b + dm.EXO_DIM] = r[b:b + dm.EXO_DIM]
        out[:dm.EXO_START] = r[:dm.EXO_START]  # the ego's motion does not depend on the agents
    return out, struck


def test_a_light_step_is_every_agent_alone_with_the_ego(magic):
    sim, z, b = magic
    data, states, rand, _ = scenarios(sim, z, b, noise=False, light=True)
    moved = 0
    for k, start in enumerate(states):
        for action in (dm.ACC, dm.CUR, dm.DEC):
            got = start.copy()
            _, _, hit = dm._transition(got, action, rand[k, 0], data, True)
            want, struck = alone_with_the_ego(start, action, rand[k, 0], data)
            assert np.array_equal(got, want)
            assert hit == struck
            full = start.copy()
            dm.step(full, action, rand[k, 0], data)
            moved += not np.array_equal(full, got)
    # The agents meet each other here: without the others to avoid, some move otherwise.
    assert moved > 0


def test_light_rollouts_step_the_light_crowd_and_nothing_else(magic):
    sim, z, b = magic
    data, states, rand, prand = scenarios(sim, z, b, light=True)
    full_data = data._replace(inputs=data.inputs._replace(params=data.inputs.params._replace(light_rollouts=False)))
    # One agent alone: nobody to ignore, so the light rollout is the full one bit for bit.
    for i in np.flatnonzero(data.inputs.valid)[:4]:
        only = np.zeros_like(data.inputs.valid)
        only[i] = True
        light_one = data._replace(inputs=data.inputs._replace(valid=only))
        full_one = full_data._replace(inputs=full_data.inputs._replace(valid=only))
        assert (dm.rollout(states[0].copy(), 0, rand[0], prand[0], light_one, DISCOUNT, 20)
                == dm.rollout(states[0].copy(), 0, rand[0], prand[0], full_one, DISCOUNT, 20))
    # Twenty agents: the rollouts end elsewhere, and the tree's step is the full model's.
    ends = []
    for k, start in enumerate(states):
        light_row, full_row = start.copy(), start.copy()
        dm.rollout(light_row, 0, rand[k], prand[k], data, DISCOUNT, 20)
        dm.rollout(full_row, 0, rand[k], prand[k], full_data, DISCOUNT, 20)
        ends.append(np.array_equal(light_row, full_row))
        a, c = start.copy(), start.copy()
        assert dm.step(a, dm.CUR, rand[k, 0], data) == dm.step(c, dm.CUR, rand[k, 0], full_data)
        assert np.array_equal(a, c)
    assert not all(ends)


def test_the_light_rollouts_setting_reaches_the_model_and_the_log(magic):
    sim, z, _ = magic
    for light in (False, True):
        planner = planner_for(sim, DriveConfig(light_rollouts=light))
        assert planner.model_data(z).inputs.params.light_rollouts is light
    assert "light_rollouts" not in protocol.ProtocolConfig(planners=("uniform",), runs=2).settings()
    config = protocol.ProtocolConfig(planners=("uniform",), runs=2, light_rollouts=True)
    assert config.settings()["light_rollouts"] is True
    jobs = protocol.make_jobs(config, protocol.project_scenes(["straight"]))
    assert jobs and all(job.light_rollouts for job in jobs)
    episode = protocol.job_episode(jobs[0], 2)
    assert episode.planner.light_rollouts
