"""The viser scene and the viewer against a real server and a real Episode (no browser)."""

from __future__ import annotations

import dataclasses
import socket
import time

import numpy as np
import pytest
import viser

from viz import app as app_mod
from viz import frame as frame_mod
from viz import palette, scene as scene_mod, session as session_mod
from viz.session import SessionConfig

FAST = dict(time_per_move=None, trials=5, max_steps=60)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def roundabout():
    episode, _, _ = session_mod.make_episode(SessionConfig(map="roundabout", route="train-0", planner="ttc",
                                                           **FAST))
    frames = [frame_mod.start_frame(episode)] + [frame_mod.step_frame(episode) for _ in range(3)]
    return episode, frames


@pytest.fixture
def server():
    s = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    yield s
    s.stop()


def node(server, name):
    handle = server.scene.get_handle_by_name(name)
    assert handle is not None, f"no scene node {name}"
    return handle


def test_lane_geometry_marks_junction_lanes(roundabout):
    episode, _ = roundabout
    graph = episode.scene.lane_graph()
    geo = scene_mod.lane_geometry(graph)
    num_junction = int(graph.arrays.is_junction.sum())
    assert num_junction > 0
    junction_colour = np.array(palette.JUNCTION_CENTRELINE)
    is_junction = (geo["line_colours"][:, 0] == junction_colour).all(axis=1)
    np.testing.assert_array_equal(is_junction, geo["is_junction_line"])
    # Junction lanes: centreline only; other lanes: centreline and both edges.
    n_pts = np.diff(graph.arrays.lane_start) - 1
    expected = int(sum(n if graph.graph.nodes[i]["is_junction"] else 3 * n for i, n in enumerate(n_pts)))
    assert len(geo["line_points"]) == expected
    assert geo["road_faces"].max() < len(geo["road_vertices"])


def test_scene_nodes_show_lanes_ego_agents_and_attention(roundabout, server):
    episode, frames = roundabout
    clicked = []
    view = scene_mod.SceneView(server, episode.scene.lane_graph(), on_agent_click=clicked.append)
    view.set_route(episode.state.route[:episode.state.route_n])
    frame = frames[-1]
    highlight = app_mod.auto_highlight(frame)
    assert highlight is not None
    view.show(frame, highlight)

    lanes = node(server, "/map/lanes")
    assert lanes.points.shape == view.lane_geometry["line_points"].shape
    assert (lanes.colors == palette.for_lines(palette.JUNCTION_CENTRELINE)).all(axis=-1).any()
    node(server, "/map/road")
    assert node(server, "/ego/route").visible
    body = node(server, "/ego/body")
    np.testing.assert_allclose(body.position[:2], frame.ego_xy, atol=1e-5)
    assert node(server, "/ego/label").text.split()[0] in ("ACC", "CUR", "DEC")

    agents = node(server, "/agents")
    n = len(frame.exo_id)
    shown = agents.batched_positions[:, 2] > -1.0
    assert shown.sum() == n
    np.testing.assert_allclose(agents.batched_positions[:n, :2], frame.exo_xy, atol=1e-4)
    np.testing.assert_allclose(agents.batched_scales[:n, 0], frame.exo_length, atol=1e-5)
    colours = agents.batched_colors[:n]
    is_hi = frame.exo_id == highlight
    assert (colours[is_hi] == palette.HIGHLIGHT).all()
    np.testing.assert_array_equal(colours[~is_hi], palette.KIND_COLOURS[frame.exo_kind[~is_hi]])

    # The highlighted agent's paths, each in the colour of its attention rank.
    hi_lines = node(server, "/attention/highlight")
    assert hi_lines.visible
    slot = frame.observed_slot(highlight)
    levels = palette.rank_levels(frame.q[slot], frame.path_valid[slot])
    want = {tuple(palette.for_lines(palette.RANK_COLOURS[lv])) for lv in levels[levels >= 0]}
    got = {tuple(c) for c in hi_lines.colors.reshape(-1, 3)}
    assert got == want
    num_segments = sum(int(frame.path_num_points[slot, m]) - 1 for m in np.flatnonzero(frame.path_valid[slot]))
    assert len(hi_lines.points) == num_segments
    # Every other observed agent: its most-attended path, dotted.
    others = node(server, "/attention/others")
    num_others = int((frame.obs_valid & frame.path_valid.any(axis=1)).sum()) - 1
    if num_others:
        assert others.visible
        assert {tuple(c) for c in others.colors.reshape(-1, 3)} == {tuple(palette.for_lines(palette.MOST_ATTENDED))}

    # A click on an agent instance names that agent.
    view._clicked(type("Event", (), {"instance_index": 2})())
    view._clicked(type("Event", (), {"instance_index": None})())
    view._clicked(type("Event", (), {"instance_index": 10_000})())
    assert clicked == [int(frame.exo_id[2])]


def test_four_intentions_get_the_four_colours(roundabout, server):
    episode, frames = roundabout
    frame = frames[-1]
    slot = int(np.flatnonzero(frame.obs_valid)[0])
    q = frame.q.copy()
    valid = frame.path_valid.copy()
    paths = frame.paths.copy()
    valid[slot, :4] = True
    for m in range(4):
        paths[slot, m] = frame.paths[slot, 0] + np.float32(3.0 * m)
    q[slot] = 0.0
    q[slot, :4] = [0.1, 0.4, 0.2, 0.3]
    nums = frame.path_num_points.copy()
    nums[slot, :4] = frame.path_num_points[slot, 0]
    f = dataclasses.replace(frame, q=q, path_valid=valid, paths=paths, path_num_points=nums)
    hi, _ = scene_mod.attention_lines(f, int(f.obs_id[slot]))
    assert hi["levels"][:4].tolist() == [0, 3, 1, 2]
    assert {tuple(c) for c in hi["colours"].reshape(-1, 3)} == {tuple(c) for c in palette.RANK_COLOURS}
    # The most attended is drawn last (on top).
    assert tuple(hi["colours"][-1, 0]) == palette.PURPLE


def test_no_attention_before_the_first_decision(roundabout, server):
    episode, frames = roundabout
    view = scene_mod.SceneView(server, episode.scene.lane_graph())
    view.show(frames[0], app_mod.auto_highlight(frames[0]))
    assert not node(server, "/attention/highlight").visible
    assert not node(server, "/attention/others").visible


def test_agent_capacity_grows(roundabout, server):
    episode, frames = roundabout
    view = scene_mod.SceneView(server, episode.scene.lane_graph())
    frame = frames[1]
    many = 150
    idx = np.arange(many) % len(frame.exo_id)
    big = dataclasses.replace(frame, **{k: getattr(frame, k)[idx] for k in (
        "exo_id", "exo_kind", "exo_xy", "exo_heading", "exo_speed", "exo_length", "exo_width")})
    view.show(big, None)
    assert len(node(server, "/agents").batched_positions) >= many
    assert (node(server, "/agents").batched_positions[:, 2] > -1).sum() == many


def wait_until(cond, timeout=60.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.05)
    return False


def test_live_app_plays_pauses_steps_resets_and_survives_bad_values(monkeypatch, tmp_path):
    def no_leader(name, seed=0, checkpoint=None):
        if name == "leader":
            raise ImportError("no module named leader.learning.shipped")
        from leader import attention

        return {"uniform": attention.UniformAttention, "ttc": attention.TTCAttention}[name]()

    monkeypatch.setattr("leader.attention.make_attention", no_leader)
    config = SessionConfig(map="straight", route="train-0", planner="leader", behaviours="none", **FAST)
    app = app_mod.VizApp.live(config, port=free_port(), record_path=str(tmp_path / "rec.npz"))
    try:
        s = app.session
        app.start()
        assert s.wait_for(3, timeout=60)
        # LEADER could not load: DESPOT-TTC with a notice.
        assert s.planner_used == "DESPOT-TTC"
        assert "LEADER is not available" in app.notice_text and "DESPOT-TTC" in app.notice_text
        assert "DESPOT-TTC" in app.status.content
        assert app.highlight_id is not None and app.frames_drawn >= 3

        # Setting a button group's value clicks it, as a browser does.
        app.run_buttons.value = "Pause"
        time.sleep(0.5)
        n = s.decisions_in_episode()
        time.sleep(0.5)
        assert s.decisions_in_episode() == n
        app.run_buttons.value = "Step"
        assert s.wait_for(n + 1, timeout=30)
        time.sleep(0.3)
        assert s.decisions_in_episode() == n + 1

        # Bad GUI values: a notice, and the simulation goes on.
        app.speed.value = 0.0
        assert "speed must be positive" in app.notice_text
        app.seed.value = -3
        app.run_buttons.value = "Reset"
        assert "whole number" in app.notice_text

        # Highlight an agent by clicking it, then back to automatic.
        frame = s.current()
        agent = int(frame.obs_id[np.flatnonzero(frame.obs_valid)[0]])
        app._agent_clicked(agent)
        assert app.highlight_id == agent and f"Agent {agent}" in app.bars.content
        app.highlight_menu.value = app_mod.AUTO
        assert app.highlight_choice is None

        # Save, then reset to a new seed and planner: a new episode starts at step 0.
        path = s.save()
        assert frame_mod.load_replay(path).meta["planner"] == "DESPOT-TTC"
        old = s.episode
        app.seed.value = 7
        app.planner_menu.value = "DESPOT-Uniform"  # changing the planner resets
        assert wait_until(lambda: s.episode is not old)
        assert s.config.seed == 7 and s.planner_used == "DESPOT-Uniform"
        app.run_buttons.value = "Play"
        assert s.wait_for(2, timeout=60)
        assert s.frames[0].t == -1 and s.frames[1].t == 0
    finally:
        app.close()
    assert not app.session._thread.is_alive()
    # With a record path, stopping saves the episode in progress.
    assert frame_mod.load_replay(tmp_path / "rec.npz").meta["planner"] == "DESPOT-Uniform"


def test_replay_app_seeks_and_plays(roundabout, tmp_path):
    episode, frames = roundabout
    path = frame_mod.save_replay(tmp_path / "r.npz", frames, episode.state.route[:episode.state.route_n],
                                 {"map": "roundabout", "route": "train-0", "planner": "DESPOT-TTC", "seed": 1})
    app = app_mod.VizApp.replay(str(path), port=free_port())
    try:
        app.start()
        assert app.session.index == 0 and app.frames_drawn == 1
        app.time_slider.value = 2
        assert app.session.index == 2
        np.testing.assert_allclose(node(app.server, "/ego/body").position[:2], frames[3].ego_xy, atol=1e-5)
        app.session.set_speed(4.0)
        app.session.seek(0)
        app.session.play()
        assert wait_until(lambda: app.session.index == len(app.session.frames) - 1, timeout=10)
        assert wait_until(lambda: not app.session.playing, timeout=5)
        assert app.time_slider.value == app.session.index
    finally:
        app.close()


def test_viz_command_parses_its_options():
    import argparse

    from leader_cli.commands import viz

    parser = argparse.ArgumentParser()
    viz.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["viz"])
    assert (args.host, args.port, args.map, args.planner, args.behaviours, args.replay) == (
        "127.0.0.1", 8080, "magic", "belief", None, None)
    args = parser.parse_args(["viz", "--port", "9000", "--replay", "x.npz", "--host", "0.0.0.0"])
    assert (args.port, args.replay, args.host) == (9000, "x.npz", "0.0.0.0")
    assert viz.run(parser.parse_args(["viz", "--map", "no-such-map"])) == 2


def test_the_view_opens_on_q_equals_b_with_behaviours():
    from leader import attention

    config = SessionConfig()
    assert (config.planner, config.behaviours, config.planner_name) == ("belief", None, "belief_beh")
    # The menu lists labels, the default first; no ceiling, no RL policy, no proposal measured useless.
    assert next(iter(session_mod.PLANNERS)) == attention.planner("belief_beh").label
    assert set(session_mod.PLANNERS.values()) == {"uniform", "ttc", "belief", "leader", "belief_beh", "leader_beh"}
    assert SessionConfig(planner="leader").planner_name == "leader_beh"
    assert SessionConfig(planner="ttc").planner_name == "ttc"
    with pytest.raises(ValueError, match="not offered in the view"):
        SessionConfig(planner="ttc", behaviours="ttc")
    with pytest.raises(ValueError, match="unknown planner 'esac'|driving policy"):
        SessionConfig(planner="esac")


def test_only_a_learned_planner_falls_back(monkeypatch):
    def broken(name, seed=0, checkpoint=None):
        if name != "ttc":
            raise ImportError(f"no {name} today")
        from leader import attention

        return attention.TTCAttention()

    monkeypatch.setattr("leader.attention.make_attention", broken)
    _, used, notice = session_mod.build_attention("leader_beh", seed=1)
    assert used == "DESPOT-TTC" and notice.startswith("LEADER + behaviours (q = b over them) is not available")
    with pytest.raises(ImportError, match="no belief_beh today"):
        session_mod.build_attention("belief_beh", seed=1)


def test_the_view_names_a_learned_planners_checkpoint_and_its_simulator(tmp_path):
    import hashlib

    from leader import attention
    from leader.learning.checkpoint import load_checkpoint, save_checkpoint
    from leader.learning.shipped import SHIPPED

    if not SHIPPED.is_file():
        pytest.skip("no shipped checkpoint in this checkout")

    digest = hashlib.sha256(SHIPPED.read_bytes()).hexdigest()[:12]
    assert session_mod.checkpoint_note() == (f"checkpoint leader.pt (sha256 {digest}), trained on an earlier "
                                             "simulator; commit not recorded")
    tensors, meta = load_checkpoint(SHIPPED)
    run = tmp_path / "run"
    save_checkpoint(run / "last.pt", tensors, {**meta, session_mod.TRAINED_COMMIT: "0123abc"})
    note = session_mod.checkpoint_note(str(run))
    assert note.startswith("checkpoint last.pt (sha256 ") and note.endswith("trained on simulator commit 0123abc")

    # The page shows it while LEADER runs (and a recording keeps it); DESPOT-TTC has none.
    app = app_mod.VizApp.live(SessionConfig(map="straight", route="train-0", planner="leader", **FAST),
                              port=free_port(), autoplay=False)
    try:
        app.start()
        assert wait_until(lambda: app.checkpoint_info.visible)
        assert digest in app.checkpoint_info.content
        assert app.planner_menu.value == attention.planner("leader_beh").label
        assert app.session.meta()["checkpoint"] == session_mod.checkpoint_note()
        app.planner_menu.value = "DESPOT-TTC"
        assert wait_until(lambda: not app.checkpoint_info.visible)
        assert app.session.planner_used == "DESPOT-TTC" and "checkpoint" not in app.session.meta()
    finally:
        app.close()


def input_labels(app) -> set[str]:
    """Labels of the page's input elements (what a browser can send values to)."""
    return {h.label for h in app.server.gui._gui_input_handle_from_uuid.values()}


CONTROLS = ("map_menu", "route_menu", "planner_menu", "seed", "run_buttons", "speed", "record", "time_slider")


def test_loopback_hosts_and_the_network_warning():
    for host in ("127.0.0.1", "127.8.0.1", "::1", "[::1]", "localhost", "LocalHost", "viz.localhost", "::ffff:127.0.0.1"):
        assert app_mod.is_loopback(host), host
        assert app_mod.network_warning(host, 8080) == ""
    for host in ("0.0.0.0", "::", "", "192.168.1.20", "10.0.0.7", "fe80::1%eth0"):
        assert not app_mod.is_loopback(host), host
    warning = app_mod.network_warning("0.0.0.0", 8080)
    assert "not a loopback address" in warning and "port 8080" in warning and "no login" in warning
    assert "write recordings" in warning and "--view-only" in warning
    assert "view only" in app_mod.network_warning("0.0.0.0", 8080, view_only=True)


def test_viz_command_warns_off_loopback(capsys):
    import argparse

    from leader_cli.commands import viz

    parser = argparse.ArgumentParser()
    viz.register(parser.add_subparsers(dest="command"))
    # An unknown map stops the command after the warning and before any server starts.
    assert viz.run(parser.parse_args(["viz", "--host", "0.0.0.0", "--map", "no-such-map"])) == 2
    err = capsys.readouterr().err
    assert "WARNING: --host '0.0.0.0' is not a loopback address" in err and "no scene named 'no-such-map'" in err
    assert viz.run(parser.parse_args(["viz", "--host", "localhost", "--map", "no-such-map"])) == 2
    assert "WARNING" not in capsys.readouterr().err
    assert viz.run(parser.parse_args(["viz", "--view-only", "--paused"])) == 2
    assert "do not go together" in capsys.readouterr().err


def test_view_only_live_app_has_no_controls_and_refuses_control_actions(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # where a refused save would have written
    config = SessionConfig(map="straight", route="train-0", planner="ttc", **FAST)
    full = app_mod.VizApp.live(config, port=free_port(), autoplay=False)
    try:
        assert {"map", "route", "planner", "seed", "run", "speed", "Save recording"} <= input_labels(full)
    finally:
        full.close()

    app = app_mod.VizApp.live(config, port=free_port(), autoplay=False, view_only=True)
    try:
        assert all(getattr(app, name) is None for name in CONTROLS)
        assert input_labels(app) == {"highlight", "follow ego"}
        s = app.session
        app.start()
        assert s.wait_for(2, timeout=60)  # it plays by itself
        episode = s.episode
        for action in (lambda: app._run_clicked(None), app._reset, lambda: app._save_clicked(None),
                       lambda: app._speed_changed(None), lambda: app._map_changed(None),
                       lambda: app._episode_changed(None)):
            app.show_notice("")
            action()
            assert app.notice_text == app_mod.VIEW_ONLY_REFUSED
        assert s.playing and s.episode is episode and s.config == config
        assert list(tmp_path.iterdir()) == []
    finally:
        app.close()


def test_view_only_replay_plays_without_controls(roundabout, tmp_path):
    episode, frames = roundabout
    path = frame_mod.save_replay(tmp_path / "r.npz", frames, episode.state.route[:episode.state.route_n],
                                 {"map": "roundabout", "route": "train-0", "planner": "DESPOT-TTC", "seed": 1})
    app = app_mod.VizApp.replay(str(path), port=free_port(), view_only=True)
    try:
        assert all(getattr(app, name) is None for name in CONTROLS)
        assert input_labels(app) == {"highlight", "follow ego"}
        app.session.set_speed(4.0)
        app.start()
        assert wait_until(lambda: app.session.index == len(app.session.frames) - 1, timeout=10)
        app._time_moved(None)
        assert app.notice_text == app_mod.VIEW_ONLY_REFUSED
    finally:
        app.close()
