"""The viewer: a viser server, its GUI, and a live or replayed session drawn into one scene.

    app = VizApp.live(SessionConfig(), host="127.0.0.1", port=8080)   # or VizApp.replay("run.npz")
    app.start()        # the session thread; the server already serves
    ...
    app.close()

Threads: the session steps the episode in its own thread and calls
:meth:`VizApp._on_frame`; viser runs the GUI callbacks in its threads. The
scene and the GUI are only touched under ``render_lock``; the session's state
only under the session's own lock. Every callback catches its errors and shows
them as a notice, so a bad GUI value never stops the simulation; viser keeps
serving when a tab closes, and every tab sees the same simulation.

The page has no login: whoever reaches the port may use it. ``view_only``
builds it without the controls (no map, route, planner or seed choice, no
play / pause / step / reset, no speed, no recording), for a shared network;
the attention panel's highlight and "follow ego" stay, as they change only
what is drawn.
"""

from __future__ import annotations

import contextlib
import functools
import ipaddress
import signal
import socket
import threading
import time
import traceback

import numpy as np
import viser
import viser.uplot

from leader import attention as attention_mod
from sim2d.scene import project_scene_names, resolve_scene
from viz import palette, panel
from viz.frame import Frame, load_replay
from viz.scene import SceneView
from viz.session import LABELS, PLANNERS, LiveSession, ReplaySession, SessionConfig

AUTO = "auto (nearest)"
NEAREST_CHOICES = 8
VIEW_ONLY_REFUSED = "view only: this page's controls are off"
STOP_WAIT = 1.0
"""[s] How long a view stopped by a signal waits for the session's decision in progress. A decision at the
default budget takes less; a first episode on a cold numba cache compiles for minutes and is not waited for
(the session's thread is a daemon, and the recording holds the decisions made)."""


def _guarded(method):
    """Run a GUI callback, turning any error into a notice instead of an exception in viser's thread."""

    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except Exception as exc:  # noqa: BLE001
            traceback.print_exc()
            self.show_notice(f"{type(exc).__name__}: {exc}")
        return None

    return wrapper


def _control(method):
    """A GUI callback that acts on the simulation or writes files: refused in a view-only app."""

    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        if self.view_only:
            self.show_notice(VIEW_ONLY_REFUSED)
            return None
        return method(self, *args, **kwargs)

    return wrapper


def map_choices(current: str, given=()) -> list[str]:
    """The map control's entries: ``current`` and the ``given`` scenes (in order, once each), then the project's
    own scenes."""
    project = project_scene_names()
    mine = [m for m in dict.fromkeys([current, *given]) if m not in project]
    return mine + project


def is_loopback(host: str) -> bool:
    """Whether a server bound to ``host`` is reachable from this machine only.

    ``localhost`` (and ``*.localhost``) and loopback addresses (127.0.0.0/8,
    ::1) are; the wildcard (``0.0.0.0``, ``::``, empty) and any other address
    are not. Another host name counts as loopback only where every address it
    resolves to is one.
    """
    name = host.strip().strip("[]").rstrip(".").lower()
    if name == "localhost" or name.endswith(".localhost"):
        return True
    if not name:
        return False
    try:
        return _is_loopback_address(name)
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(name, None)
    except OSError:
        return False
    return bool(infos) and all(_is_loopback_address(info[4][0]) for info in infos)


def _is_loopback_address(text: str) -> bool:
    address = ipaddress.ip_address(text.split("%")[0])  # drop an IPv6 zone (fe80::1%eth0)
    mapped = getattr(address, "ipv4_mapped", None)
    return (mapped or address).is_loopback


def network_warning(host: str, port: int, view_only: bool = False) -> str:
    """The warning to print before serving on ``host``, or ``""`` for a loopback address."""
    if is_loopback(host):
        return ""
    who = f"anyone who can reach port {port} of this machine"
    if view_only:
        return (f"WARNING: --host {host!r} is not a loopback address: {who} can watch this page "
                "(view only: no controls). The page has no login.")
    return (f"WARNING: --host {host!r} is not a loopback address: {who} can open this page, drive the "
            "simulation and make this server write recordings. The page has no login. Use --view-only to "
            "show the scene without the controls, or --host 127.0.0.1 for this machine only.")


def auto_highlight(frame: Frame, previous: int | None = None, k: int = NEAREST_CHOICES) -> int | None:
    """The agent to highlight when none is chosen: among the ``k`` nearest observed agents, the one whose
    attention tells the most intentions apart (most distinct rank colours), the nearest of equals.

    ``previous`` keeps its place while it still shows at least as many colours, so the
    highlight does not hop between agents from one frame to the next.
    """
    slots = np.flatnonzero(frame.obs_valid & frame.path_valid.any(axis=1))
    if not len(slots):
        return None
    # Observation slots are nearest first.
    slots = slots[:k]
    levels = palette.rank_levels(frame.q[slots], frame.path_valid[slots])
    distinct = np.array([len(np.unique(lv[lv >= 0])) for lv in levels]) if frame.is_decision else np.ones(len(slots))
    intentions = frame.path_valid[slots].sum(axis=1)
    score = distinct * 10 + np.minimum(intentions, 9)
    best = int(np.argmax(score))
    ids = frame.obs_id[slots]
    if previous is not None and previous in ids:
        j = int(np.flatnonzero(ids == previous)[0])
        if distinct[j] >= distinct[best]:
            return int(previous)
    return int(ids[best])


def nearest_observed(frame: Frame, k: int = NEAREST_CHOICES) -> list[int]:
    """Ids of up to ``k`` observed agents, nearest first."""
    ids = [int(i) for i, v in zip(frame.obs_id, frame.obs_valid) if v]
    return ids[:k]


class VizApp:
    """A viser server showing one session.

    Use :meth:`live` or :meth:`replay` to make one.
    """

    def __init__(self, server: viser.ViserServer, session, map_name: str, *, is_replay: bool,
                 view_only: bool = False, maps: tuple[str, ...] = ()):
        self.server = server
        self.maps = tuple(maps)
        self.session = session
        self.is_replay = is_replay
        self.view_only = view_only
        self.render_lock = threading.RLock()
        self.map_name = map_name
        self.highlight_choice: int | None = None  # None: automatic
        self.highlight_id: int | None = None
        self.frames_drawn = 0
        self.draw_seconds = 0.0
        self._shown_episode = None
        self._setting = False
        self._last_ego = None
        self.notice_text = ""
        self.view = SceneView(server, resolve_scene(map_name).lane_graph(), on_agent_click=self._agent_clicked)
        self._build_gui()
        server.on_client_connect(self._client_connected)
        session.on_frame = self._on_frame

    # ------------------------------------------------------------------ construction
    @classmethod
    def live(cls, config: SessionConfig, host: str = "127.0.0.1", port: int = 8080, record_path: str | None = None,
             autoplay: bool = True, view_only: bool = False, maps=()) -> "VizApp":
        """A live episode; ``view_only``: the page has no controls (the episode plays from the start).

        ``maps``: scene names or files the map control lists before the project's own scenes (with
        ``config.map``, which is always listed).
        """
        server = viser.ViserServer(host=host, port=port, label="LEADER", verbose=False)
        try:
            session = LiveSession(config, record_path=record_path)
            app = cls(server, session, config.map, is_replay=False, view_only=view_only, maps=tuple(maps))
            session.on_notice = app.show_notice
            session.playing = autoplay or view_only
        except BaseException:
            server.stop()
            raise
        return app

    @classmethod
    def replay(cls, path: str, host: str = "127.0.0.1", port: int = 8080, view_only: bool = False) -> "VizApp":
        """A recorded episode; ``view_only``: the page has no controls (the replay plays once from the start)."""
        replay = load_replay(path)
        server = viser.ViserServer(host=host, port=port, label="LEADER replay", verbose=False)
        try:
            session = ReplaySession(replay)
            session.playing = view_only
            app = cls(server, session, replay.meta["map"], is_replay=True, view_only=view_only)
            app.view.set_route(replay.route)
            app.show_notice(f"replay of {path}: {replay.meta.get('planner')} on {replay.meta['map']} / "
                            f"{replay.meta.get('route')}, seed {replay.meta.get('seed')}, "
                            f"{len(replay.frames)} decisions")
            if replay.meta.get("checkpoint"):
                app.checkpoint_info.content = f"_{replay.meta['checkpoint']}_"
                app.checkpoint_info.visible = True
        except BaseException:
            server.stop()
            raise
        return app

    @property
    def url(self) -> str:
        host = self.server.get_host()
        shown = "127.0.0.1" if host in ("0.0.0.0", "") else host
        return f"http://{shown}:{self.server.get_port()}"

    def start(self) -> None:
        self.session.start()

    def close(self, timeout: float = 5.0) -> None:
        """Stop the session, waiting up to ``timeout`` [s] for its decision in progress, and the server."""
        self.session.stop(timeout)
        self.server.stop()

    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.configure_theme(control_width="large", dark_mode=False)
        self.title = gui.add_markdown("**LEADER**: learned attention over exo-agents' intentions")
        self.notice = gui.add_markdown("", visible=False)
        cold = None if self.is_replay else getattr(self.session, "first_run", None)
        self.status = gui.add_markdown(f"Starting: {cold} ..." if cold else "Starting ...")
        # Which checkpoint a learned planner runs, and the simulator it was trained on; hidden for the others.
        self.checkpoint_info = gui.add_markdown("", visible=False)
        # The controls' handles; None where the page has no such control.
        self.time_slider = self.run_buttons = self.speed = None
        self.map_menu = self.route_menu = self.planner_menu = self.seed = self.record = None
        if self.view_only:
            gui.add_markdown("_View only: this page has no controls._")
        elif self.is_replay:
            with gui.add_folder("Replay"):
                n = len(self.session.frames)
                self.time_slider = gui.add_slider("decision", min=0, max=max(n - 1, 1), step=1, initial_value=0)
                self.time_slider.on_update(self._time_moved)
                self.run_buttons = gui.add_button_group("run", ("Play", "Pause", "Step"))
                self.run_buttons.on_click(self._run_clicked)
                self.speed = gui.add_slider("speed", min=0.25, max=4.0, step=0.25, initial_value=1.0)
                self.speed.on_update(self._speed_changed)
        else:
            c = self.session.config
            with gui.add_folder("Episode"):
                maps = map_choices(c.map, self.maps)
                self.map_menu = gui.add_dropdown("map", maps, initial_value=c.map)
                self.route_menu = gui.add_dropdown("route", self._route_names(c.map), initial_value=c.route)
                self.planner_menu = gui.add_dropdown("planner", tuple(PLANNERS), initial_value=LABELS[c.planner_name])
                self.seed = gui.add_number("seed", c.seed, min=0, step=1)
                self.run_buttons = gui.add_button_group("run", ("Play", "Pause", "Step", "Reset"))
                self.speed = gui.add_slider("speed", min=0.25, max=4.0, step=0.25, initial_value=1.0,
                                            hint="simulated seconds per second; the planner may not keep up above 1")
                self.record = gui.add_button("Save recording", icon=viser.Icon.DEVICE_FLOPPY,
                                             hint="write this episode to a replay file (and download it)")
                self.map_menu.on_update(self._map_changed)
                self.route_menu.on_update(self._episode_changed)
                self.planner_menu.on_update(self._episode_changed)
                self.run_buttons.on_click(self._run_clicked)
                self.speed.on_update(self._speed_changed)
                self.record.on_click(self._save_clicked)
        with gui.add_folder("Attention"):
            self.highlight_menu = gui.add_dropdown("highlight", (AUTO,), initial_value=AUTO,
                                                   hint="or click an agent in the scene")
            self.highlight_menu.on_update(self._highlight_changed)
            self.follow = gui.add_checkbox("follow ego", True)
            self.bars = gui.add_html(panel.belief_attention_html(None, None))
            self.legend = gui.add_html(panel.legend_html())
        with gui.add_folder("Figures"):
            self.figures_text = gui.add_markdown("")
            x_scale = {"x": {"time": False, "auto": True}}
            empty = (np.zeros(1), np.zeros(1))
            self.speed_plot = gui.add_uplot(empty, ({"label": "t [s]"}, {"label": "speed [m/s]", "stroke": "#00a0a0",
                                                                          "width": 2}),
                                            scales=x_scale, aspect=2.2)
            self.reward_plot = gui.add_uplot(empty, ({"label": "t [s]"}, {"label": "reward", "stroke": "#d06000",
                                                                           "width": 2}),
                                             scales=x_scale, aspect=2.2)

    def _route_names(self, map_name: str) -> tuple[str, ...]:
        return tuple(r.name for r in resolve_scene(map_name).routes)

    # ------------------------------------------------------------------ drawing
    def show_notice(self, text: str) -> None:
        """Show a message in the GUI (and keep it until the next one)."""
        self.notice_text = text
        self.notice.content = f"_{text}_" if text else ""
        self.notice.visible = bool(text)

    def _on_frame(self, session, frame: Frame) -> None:
        t0 = time.perf_counter()
        with self.render_lock:
            if not self.is_replay and session.episode is not self._shown_episode:
                self._new_episode(session)
            self._draw(frame)
        self.draw_seconds += time.perf_counter() - t0
        self.frames_drawn += 1

    def _new_episode(self, session) -> None:
        episode = session.episode
        if session.config.map != self.map_name:
            self.map_name = session.config.map
            self.view.set_map(episode.scene.lane_graph())
        self.view.set_route(episode.state.route[:episode.state.route_n])
        start, heading = episode.state.ego[:2], float(episode.state.ego[2])
        self.view.aim_camera(start, heading)
        for client in self.server.get_clients().values():
            try:
                self.view.aim_camera(start, heading, client)
            except Exception:  # noqa: BLE001 - a client without a camera yet gets the initial one
                pass
        self._last_ego = np.array(start)
        self._shown_episode = episode
        self.checkpoint_info.content = f"_{session.checkpoint_text}_" if session.checkpoint_text else ""
        self.checkpoint_info.visible = bool(session.checkpoint_text)
        self.highlight_choice = self.highlight_id = None

    def _draw(self, frame: Frame) -> None:
        choice = self.highlight_choice
        if choice is not None and frame.observed_slot(choice) < 0 and choice not in frame.exo_id:
            self.show_notice(f"agent {choice} has left; highlighting the nearest again")
            choice = self.highlight_choice = None
        self.highlight_id = auto_highlight(frame, self.highlight_id) if choice is None else choice
        self.view.show(frame, self.highlight_id)
        frames, index = self.session.snapshot()
        figs = panel.figures(frames[:index + 1])
        with self.server.atomic():
            self.status.content = panel.status_markdown(frame, figs, self.session.planner_used)
            self.bars.content = panel.belief_attention_html(frame, self.highlight_id)
            options = (AUTO,) + tuple(str(i) for i in nearest_observed(frame))
            if choice is not None and str(choice) not in options:
                options += (str(choice),)
            self._setting = True
            try:
                if tuple(self.highlight_menu.options) != options:
                    self.highlight_menu.options = options
                self.highlight_menu.value = AUTO if choice is None else str(choice)
                if self.time_slider is not None:
                    self.time_slider.value = index
            finally:
                self._setting = False
            if len(figs["time"]):
                self.figures_text.content = (
                    f"reward {figs['reward'][-1]:.2f} &middot; collisions {int(figs['collisions'][-1])} &middot; "
                    f"travelled {figs['distance'][-1]:.1f} m &middot; speed {figs['speed'][-1]:.1f} m/s")
                self.speed_plot.data = (figs["time"], figs["speed"])
                self.reward_plot.data = (figs["time"], figs["reward"])
            else:
                self.figures_text.content = "no decision yet"
            self._follow(frame)

    def _follow(self, frame: Frame) -> None:
        ego = frame.ego_xy
        if self._last_ego is not None and self.follow.value:
            delta = np.array([*(ego - self._last_ego), 0.0])
            if np.all(np.isfinite(delta)) and np.hypot(delta[0], delta[1]) > 1e-6:
                for client in self.server.get_clients().values():
                    try:
                        client.camera.position = client.camera.position + delta
                    except Exception:  # noqa: BLE001 - a client that has not reported its camera yet
                        pass
        self._last_ego = np.array(ego)

    def redraw(self) -> None:
        """Draw the session's current frame again (after a highlight change)."""
        frame = self.session.current()
        if frame is not None:
            with self.render_lock:
                self._draw(frame)

    # ------------------------------------------------------------------ callbacks (viser threads)
    @_guarded
    def _client_connected(self, client) -> None:
        frame = self.session.current()
        if frame is None:
            self.view.aim_camera(self.view.map_centre, client=client, height=self.view.map_extent)
        else:
            self.view.aim_camera(frame.ego_xy, float(frame.ego[2]), client)

    @_guarded
    def _agent_clicked(self, agent_id: int) -> None:
        self.highlight_choice = int(agent_id)
        self.redraw()

    @_guarded
    def _highlight_changed(self, _event) -> None:
        if self._setting:
            return
        value = self.highlight_menu.value
        self.highlight_choice = None if value == AUTO else int(value)
        self.redraw()

    @_guarded
    @_control
    def _run_clicked(self, _event) -> None:
        what = self.run_buttons.value
        if what == "Play":
            self.session.play()
        elif what == "Pause":
            self.session.pause()
        elif what == "Step":
            self.session.step_once()
        elif what == "Reset":
            self._reset()

    @_control
    def _reset(self) -> None:
        seed = self.seed.value
        if seed is None or not float(seed).is_integer() or seed < 0:
            raise ValueError(f"the seed must be a whole number >= 0, not {seed!r}")
        chosen = attention_mod.planner(PLANNERS[self.planner_menu.value])
        self.session.reset(map=self.map_menu.value, route=self.route_menu.value, planner=chosen.attention,
                           behaviours=chosen.behaviours, seed=int(seed))

    @_guarded
    @_control
    def _speed_changed(self, _event) -> None:
        self.session.set_speed(float(self.speed.value))

    @_guarded
    @_control
    def _map_changed(self, _event) -> None:
        names = self._route_names(self.map_menu.value)
        self._setting = True
        try:
            self.route_menu.options = names
            self.route_menu.value = names[0]
        finally:
            self._setting = False
        self._reset()

    @_guarded
    @_control
    def _episode_changed(self, _event) -> None:
        if not self._setting:
            self._reset()

    @_guarded
    @_control
    def _save_clicked(self, event) -> None:
        path = self.session.save()
        self.show_notice(f"recorded {path}")
        print(f"leader viz: recorded {path}", flush=True)
        if event is not None and getattr(event, "client", None) is not None:
            event.client.send_file_download(path.name, path.read_bytes())

    @_guarded
    @_control
    def _time_moved(self, _event) -> None:
        if self._setting:
            return
        self.session.pause()
        self.session.seek(int(self.time_slider.value))


@contextlib.contextmanager
def interrupts():
    """Inside the block SIGINT (Ctrl-C) and SIGTERM (``kill``, a service manager's stop) raise
    :class:`KeyboardInterrupt` in the main thread; the old handlers come back after it.

    A shell that starts a background job ignores SIGINT, so the view takes both signals back.
    """

    def interrupt(signum, _frame):
        raise KeyboardInterrupt

    old = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    for sig in old:
        signal.signal(sig, interrupt)
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def serve_forever(app: VizApp, ready: str | None = None) -> None:
    """Start the session, run until Ctrl-C or SIGTERM, then shut the session and the server down (saving a recording).

    The session's decision in progress gets :data:`STOP_WAIT` to finish; a
    signal during the shutdown is ignored, so that it is not cut short.

    Args:
        app: the view, its server already up.
        ready: printed once the signals are ours, so that a Ctrl-C at any
            time after it, even while the session is still starting, stops
            the view cleanly.
    """
    with interrupts():
        try:
            if ready:
                print(ready, flush=True)
            app.start()
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
        finally:
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, signal.SIG_IGN)
            app.close(STOP_WAIT)
