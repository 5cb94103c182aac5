"""Frames taken from a real Episode, and the replay file round trip."""

from __future__ import annotations

import json
from dataclasses import fields

import numpy as np
import pytest

from viz import frame as frame_mod
from viz import panel
from viz.session import SessionConfig, make_episode


@pytest.fixture(scope="module")
def episode_frames():
    episode, used, _ = make_episode(SessionConfig(map="straight", planner="ttc", time_per_move=None,
                                                  trials=5, max_steps=50))
    assert used == "DESPOT-TTC"
    start = frame_mod.start_frame(episode)
    frames = [start] + [frame_mod.step_frame(episode) for _ in range(4)]
    return episode, frames


def test_frames_hold_every_agent_and_the_planner_inputs(episode_frames):
    episode, frames = episode_frames
    start, first = frames[0], frames[1]
    assert start.t == -1 and not start.is_decision
    assert [f.t for f in frames[1:]] == [0, 1, 2, 3]
    # The first decision saw the world of the start frame.
    np.testing.assert_array_equal(first.exo_id, start.exo_id)
    np.testing.assert_array_equal(first.ego, start.ego)
    rec = episode.records[0]
    np.testing.assert_array_equal(first.q, rec.q)
    np.testing.assert_array_equal(first.belief, rec.belief)
    assert first.action == rec.action and first.reward == rec.reward
    # Every valid agent of the world is there, not only the observed ones.
    last_world = frame_mod.world_part(episode.state)
    assert len(last_world["exo_id"]) == int(episode.state.exo.valid.sum())
    assert len(first.obs_id) == episode.config.num_slots
    assert first.paths.shape[:2] == first.q.shape


def test_observed_slot(episode_frames):
    _, frames = episode_frames
    f = frames[1]
    slot = int(np.flatnonzero(f.obs_valid)[0])
    assert f.observed_slot(int(f.obs_id[slot])) == slot
    assert f.observed_slot(-12345) == -1


def test_replay_round_trip_is_exact_and_needs_no_pickle(episode_frames, tmp_path):
    episode, frames = episode_frames
    route = episode.state.route[:episode.state.route_n]
    path = frame_mod.save_replay(tmp_path / "run", frames, route, {"map": "straight", "route": "r", "seed": 1})
    assert path.name == "run.npz" and path.is_file()
    with np.load(path, allow_pickle=False) as data:
        assert all(data[k].dtype != object for k in data.files)
        meta = json.loads(str(data["meta"]))
    assert meta["num_frames"] == 4 and meta["map"] == "straight"
    replay = frame_mod.load_replay(path)
    np.testing.assert_array_equal(replay.route, route)
    assert len(replay.frames) == 4  # the start frame is not a decision
    for a, b in zip(frames[1:], replay.frames):
        for f in fields(frame_mod.Frame):
            x, y = getattr(a, f.name), getattr(b, f.name)
            if isinstance(x, np.ndarray):
                np.testing.assert_array_equal(x, y, err_msg=f.name)
                assert x.dtype == y.dtype, f.name
            else:
                assert x == y, f.name


def test_replay_rejects_other_files(tmp_path):
    other = tmp_path / "other.npz"
    np.savez(other, meta=np.array(json.dumps({"format": "something else"})))
    with pytest.raises(ValueError, match="not a leader-viz-replay"):
        frame_mod.load_replay(other)
    with pytest.raises(ValueError, match="no decision"):
        frame_mod.save_replay(tmp_path / "x.npz", [], np.zeros((2, 2)), {})


def test_figures_accumulate(episode_frames):
    _, frames = episode_frames
    figs = panel.figures(frames)
    assert len(figs["time"]) == 4
    np.testing.assert_allclose(figs["reward"], np.cumsum([f.reward for f in frames[1:]]))
    assert (np.diff(figs["distance"]) >= 0).all()
    np.testing.assert_allclose(figs["time"], np.arange(4) / 3.0)
    html = panel.belief_attention_html(frames[1], int(frames[1].obs_id[np.flatnonzero(frames[1].obs_valid)[0]]))
    assert "<table" in html and "script" not in html


@pytest.fixture(scope="module")
def behaviour_frames():
    label = "DESPOT-Belief + behaviours (q = b)"
    episode, used, _ = make_episode(SessionConfig(map="straight", planner="belief", behaviours="belief",
                                                  time_per_move=None, trials=5, max_steps=50))
    assert used == label
    return episode, [frame_mod.start_frame(episode)] + [frame_mod.step_frame(episode) for _ in range(3)]


def test_frames_carry_the_behaviour_belief_and_proposal(behaviour_frames, episode_frames):
    episode, frames = behaviour_frames
    start, first = frames[0], frames[1]
    assert not start.has_behaviours and first.has_behaviours
    b_beh, q_beh = episode.records[0].behaviour
    np.testing.assert_array_equal(first.behaviour_belief, b_beh)
    np.testing.assert_array_equal(first.behaviour_q, q_beh)
    slot = int(np.flatnonzero(first.obs_valid)[0])
    assert first.behaviour_belief[slot].sum() == pytest.approx(1.0)
    agent = int(first.obs_id[slot])
    html = panel.belief_attention_html(first, agent)
    assert "towards the ego" in html and "inattentive" in html and "script" not in html
    # A planner without behaviours: none recorded, none shown.
    _, plain = episode_frames
    assert not plain[1].has_behaviours and not plain[1].behaviour_q.any()
    assert "towards the ego" not in panel.belief_attention_html(plain[1], int(plain[1].obs_id[slot]))


def test_behaviours_survive_the_replay_and_old_replays_still_load(behaviour_frames, tmp_path):
    episode, frames = behaviour_frames
    route = episode.state.route[:episode.state.route_n]
    path = frame_mod.save_replay(tmp_path / "beh", frames, route, {"map": "straight"})
    replay = frame_mod.load_replay(path)
    for a, b in zip(frames[1:], replay.frames):
        np.testing.assert_array_equal(a.behaviour_belief, b.behaviour_belief)
        np.testing.assert_array_equal(a.behaviour_q, b.behaviour_q)
    # A version-1 file (written before the behaviours): the same frames, no behaviours.
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files if not k.startswith("behaviour_")}
    meta = json.loads(str(arrays["meta"]))
    arrays["meta"] = np.array(json.dumps(dict(meta, version=1)))
    old = tmp_path / "old.npz"
    np.savez_compressed(old, **arrays)
    loaded = frame_mod.load_replay(old)
    assert len(loaded.frames) == 3 and not any(f.has_behaviours for f in loaded.frames)
    np.testing.assert_array_equal(loaded.frames[0].q, replay.frames[0].q)
    assert loaded.frames[0].behaviour_belief.shape == frames[1].behaviour_belief.shape
    arrays["meta"] = np.array(json.dumps(dict(meta, version=7)))
    np.savez_compressed(old, **arrays)
    with pytest.raises(ValueError, match="version 1, 2"):
        frame_mod.load_replay(old)
