"""The simulation behind the view: one episode stepped in a background thread, or a replay.

:class:`LiveSession` owns an :class:`leader.driving.loop.Episode` and steps it
in its own thread at the control rate (3 Hz times the chosen speed, or as
fast as the planner allows). Commands (play, pause, step, reset) come from
viser's threads; they only set fields under the session's lock and wake the
thread, so no GUI call ever waits for the planner. Each new frame goes to
``on_frame``, called in the session thread.

:class:`ReplaySession` serves the frames of a recorded episode with the same
``frames`` / ``index`` view and plays them back at the same rate.
"""

from __future__ import annotations

import dataclasses
import threading
import time
import traceback
from dataclasses import dataclass
from typing import Callable

import numpy as np

from leader import attention as attention_mod
from leader.driving.planner import LEADER_PLANNER
from viz import frame as frame_mod
from viz.frame import Frame

FALLBACK_PLANNER = "ttc"
"""The registry name of what the view runs where a learned planner's checkpoint does not load."""
DEFAULT_NAME = attention_mod.resolve(attention_mod.DEFAULT_PLANNER, view=True)
"""The registry name of the planner the view opens on (``belief_beh``: :data:`leader.attention.DEFAULT_PLANNER`)."""
# The view's planners by label (the choices of the page's menu) and the registry name of each: those of
# the registry offered in the view, the default first.
PLANNERS = {p.label: p.name for p in sorted((p for p in attention_mod.PLANNERS if p.in_view),
                                            key=lambda p: p.name != DEFAULT_NAME)}
LABELS = {name: label for label, name in PLANNERS.items()}
"""The menu's label of each registry name the view offers."""
CONTROL_DT = 1.0 / 3.0


@dataclass(frozen=True)
class SessionConfig:
    """What a live session drives.

    Attributes:
        map: project scene name or scene file.
        route: route name in the scene (e.g. ``train-0``).
        planner: the attention over intentions, a short name (``belief``; ``leader viz --planner``).
        behaviours: the proposal over behaviours (``none``, ``belief``; ``leader viz --behaviours``); None:
            the planner's own (:func:`leader.attention.default_behaviours`). The pair must be one the view
            offers (:data:`PLANNERS`).
        seed: episode seed.
        time_per_move: planning budget per decision [s] (None: use ``trials``).
        trials: fixed trial budget per decision (used when ``time_per_move`` is None).
        max_steps: episode length cap in decisions.
        checkpoint: LEADER checkpoint (None: the shipped one).
        searches: independent searches per decision, side by side in threads
            (:attr:`leader.despot.config.PlannerConfig.searches`).
    """

    map: str = "magic"
    route: str = "train-0"
    # The best planner measured so far; a learned one becomes the default only once its checkpoint was
    # trained on today's simulator and measures at least as well (leader.attention.DEFAULT_PLANNER).
    planner: str = attention_mod.DEFAULT_PLANNER
    behaviours: str | None = None
    seed: int = 1
    time_per_move: float | None = LEADER_PLANNER.time_per_move
    trials: int | None = None
    max_steps: int = 240
    checkpoint: str | None = None
    searches: int = LEADER_PLANNER.searches

    def __post_init__(self):
        attention_mod.resolve(self.planner, self.behaviours, view=True)  # a pair the view does not offer raises
        if self.time_per_move is None and self.trials is None:
            raise ValueError("give a time or a trial budget per decision")
        if self.time_per_move is not None and not self.time_per_move > 0:
            raise ValueError("time_per_move must be positive")
        if self.trials is not None and self.trials < 1:
            raise ValueError("trials must be at least 1")
        if self.max_steps < 1:
            raise ValueError("max_steps must be at least 1")
        if self.searches < 1:
            raise ValueError("searches must be at least 1")

    @property
    def planner_name(self) -> str:
        """The registry name of :attr:`planner` with :attr:`behaviours` (``belief_beh``), a key of :data:`LABELS`."""
        return attention_mod.resolve(self.planner, self.behaviours, view=True)


def build_attention(name: str, seed: int, checkpoint=None):
    """The attention of the registry's planner ``name``, falling back to DESPOT-TTC where a learned planner's
    checkpoint cannot load.

    Returns:
        (attention, the label of the planner actually used, a notice: empty, or why it fell back).
    """
    spec = attention_mod.planner(name)
    try:
        return attention_mod.make_attention(name, seed=seed, checkpoint=checkpoint), spec.label, ""
    except Exception as exc:  # noqa: BLE001 - any failure of a learned attention means: fall back
        if not spec.learned:
            raise
        why = f"{type(exc).__name__}: {exc}"
        fallback = attention_mod.planner(FALLBACK_PLANNER).label
        notice = f"{spec.label} is not available ({why}); showing {fallback} instead."
        return attention_mod.make_attention(FALLBACK_PLANNER, seed=seed), fallback, notice


TRAINED_COMMIT = "commit"
"""The key of a checkpoint's metadata that records the simulator commit it was trained on."""


def checkpoint_note(checkpoint=None) -> str:
    """What the view says of a learned planner's checkpoint: its file name, the first 12 hex digits of its
    SHA-256, and the simulator commit it was trained on where its metadata records one (:data:`TRAINED_COMMIT`).

    Args:
        checkpoint: a checkpoint file or a run folder (its ``last.pt``); None: the shipped one.

    Raises:
        leader.learning.checkpoint.CheckpointError: the file does not load.
    """
    import hashlib
    from pathlib import Path

    from leader.learning.checkpoint import load_checkpoint
    from leader.learning.shipped import SHIPPED

    path = SHIPPED if checkpoint is None else Path(checkpoint)
    if path.is_dir():
        path = path / "last.pt"
    _, meta = load_checkpoint(path)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:12]
    commit = meta.get(TRAINED_COMMIT)
    trained = (f"trained on simulator commit {commit}" if commit
               else "trained on an earlier simulator; commit not recorded")
    return f"checkpoint {path.name} (sha256 {digest}), {trained}"


def make_episode(config: SessionConfig):
    """An :class:`~leader.driving.loop.Episode` for ``config``.

    Returns:
        (episode, the planner actually used, notice).
    """
    from leader.driving.loop import DriveConfig, Episode
    from sim2d.scene import resolve_scene

    scene = resolve_scene(config.map)
    route = scene.route(config.route)
    drive = dataclasses.replace(DriveConfig(), max_steps=config.max_steps).with_searches(config.searches)
    drive = drive.with_time(config.time_per_move) if config.time_per_move is not None else drive.with_trials(
        config.trials)
    attention, used, notice = build_attention(config.planner_name, config.seed, config.checkpoint)
    return Episode(scene, route, attention, drive, seed=config.seed), used, notice


class _SessionThread:
    """The background thread of a session: started once, stopped by setting ``_stop`` under ``lock``."""

    thread_name = "leader-viz"
    lock: threading.Condition
    _stop: bool
    _thread: threading.Thread | None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name=self.thread_name, daemon=True)
        self._thread.start()

    def _stop_thread(self, timeout: float) -> None:
        with self.lock:
            self._stop = True
            self.lock.notify_all()
        if self._thread is not None:
            self._thread.join(timeout)


class LiveSession(_SessionThread):
    """One live episode stepped in a background thread.

    Args:
        config: what to drive first.
        on_frame: ``on_frame(session, frame)`` after every new frame (session thread).
        on_notice: ``on_notice(text)`` for messages to show (session thread).
        record_path: where :meth:`save` writes by default; each episode is
            also saved there when it ends, is reset, or the session stops
            (the file holds the latest one).
    """

    thread_name = "leader-viz-session"

    def __init__(self, config: SessionConfig, on_frame: Callable | None = None, on_notice: Callable | None = None,
                 record_path: str | None = None):
        self.lock = threading.Condition()
        self.config = config
        self.on_frame = on_frame
        self.on_notice = on_notice
        self.record_path = record_path
        self.speed = 1.0
        self.playing = False
        self.episode = None
        self.planner_used = LABELS[config.planner_name]
        self.checkpoint_text = ""
        """What the view says of the learned planner's checkpoint (:func:`checkpoint_note`); empty for others."""
        self.notice = ""
        self.frames: list[Frame] = []
        self.index = -1
        self.decisions = 0
        self.decision_seconds = 0.0
        self._steps_requested = 0
        self._reset_to: SessionConfig | None = config
        self._stop = False
        self._saved = False
        self._thread: threading.Thread | None = None
        from leader.driving.planner import first_run_note

        self.first_run = first_run_note()
        """What the first episode waits for on a cold numba cache (None when warm)."""

    # ------------------------------------------------------------------ commands (any thread)
    def stop(self, timeout: float = 5.0) -> None:
        """Stop the thread (after the decision in progress); with a record path, save the episode so far."""
        self._stop_thread(timeout)
        if self.record_path and self.decisions_in_episode() and not self._saved:
            self._autosave()

    def play(self) -> None:
        with self.lock:
            self.playing = True
            self.lock.notify_all()

    def pause(self) -> None:
        with self.lock:
            self.playing = False
            self.lock.notify_all()

    def step_once(self) -> None:
        with self.lock:
            self.playing = False
            self._steps_requested += 1
            self.lock.notify_all()

    def reset(self, **changes) -> None:
        """Start a new episode, with any :class:`SessionConfig` fields changed (raises on bad values)."""
        with self.lock:
            base = self._reset_to or self.config
            self._reset_to = dataclasses.replace(base, **changes)
            self.lock.notify_all()

    def set_speed(self, speed: float) -> None:
        if not (np.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be positive, not {speed!r}")
        with self.lock:
            self.speed = float(speed)
            self.lock.notify_all()

    def wait_for(self, decisions: int, timeout: float) -> bool:
        """Block until ``decisions`` decisions of the current episode are done (tests, benchmarks)."""
        end = time.monotonic() + timeout
        with self.lock:
            while self.decisions_in_episode() < decisions:
                left = end - time.monotonic()
                if left <= 0:
                    return False
                self.lock.wait(left)
        return True

    def decisions_in_episode(self) -> int:
        return sum(1 for f in self.frames if f.is_decision)

    def current(self) -> Frame | None:
        with self.lock:
            return self.frames[self.index] if self.frames else None

    def snapshot(self) -> tuple[list[Frame], int]:
        with self.lock:
            return list(self.frames), self.index

    def meta(self) -> dict:
        c = self.config
        meta = dict(map=c.map, route=c.route, planner=self.planner_used, planner_asked=c.planner_name, seed=c.seed,
                    time_per_move=c.time_per_move, trials=c.trials, max_steps=c.max_steps)
        if self.checkpoint_text:
            meta["checkpoint"] = self.checkpoint_text
        return meta

    def save(self, path: str | None = None):
        """Write the current episode's decisions to a replay file; returns the path."""
        path = path or self.record_path or default_record_name(self.config)
        with self.lock:
            frames = list(self.frames)
            route = None if self.episode is None else np.array(self.episode.state.route[:self.episode.state.route_n])
            meta = self.meta()
        if route is None:
            raise ValueError("no episode to save")
        return frame_mod.save_replay(path, frames, route, meta)

    # ------------------------------------------------------------------ the thread
    def _say(self, text: str) -> None:
        print(f"leader viz: {text}", flush=True)
        if self.on_notice is not None:
            self.on_notice(text)

    def _emit(self, frame: Frame) -> None:
        if self.on_frame is not None:
            try:
                self.on_frame(self, frame)
            except Exception:  # noqa: BLE001 - a drawing error must not stop the simulation
                traceback.print_exc()

    def _do_reset(self, config: SessionConfig) -> None:
        if self.record_path and self.decisions_in_episode() and not self._saved:
            self._autosave()
        cold = self.first_run if self.episode is None else None
        if cold:
            self._say(f"{cold} ...")
        t0 = time.monotonic()
        try:
            episode, used, notice = make_episode(config)
            start = frame_mod.start_frame(episode)
            spec = attention_mod.planner(config.planner_name)
            about = checkpoint_note(config.checkpoint) if spec.learned and used == spec.label else ""
        except Exception as exc:  # noqa: BLE001 - a bad map or route keeps the old episode running
            traceback.print_exc()
            self._say(f"cannot start {config.map} / {config.route}: {type(exc).__name__}: {exc}")
            return
        if cold:
            print(f"leader viz: compiled in {time.monotonic() - t0:.0f} s", flush=True)
            if not notice and self.on_notice is not None:
                self.on_notice("")
        with self.lock:
            self.config, self.episode, self.planner_used, self.notice = config, episode, used, notice
            self.checkpoint_text = about
            self.frames, self.index, self._steps_requested, self._saved = [start], 0, 0, False
            self.lock.notify_all()
        if notice:
            self._say(notice)
        if about:
            print(f"leader viz: {used} runs {about}", flush=True)
        self._emit(start)

    def _autosave(self) -> None:
        try:
            self._say(f"recorded {self.save()}")
            self._saved = True
        except Exception as exc:  # noqa: BLE001
            self._say(f"could not record: {exc}")

    def _run(self) -> None:
        next_time = time.monotonic()
        while True:
            with self.lock:
                while not (self._stop or self._reset_to is not None or self._steps_requested
                           or (self.playing and self.episode is not None and not self.episode.done)):
                    self.lock.wait()
                if self._stop:
                    return
                reset_to, self._reset_to = self._reset_to, None
                if reset_to is None and self.playing:
                    wait = next_time - time.monotonic()
                    if wait > 0:
                        # Woken early by a command: go round and look again.
                        self.lock.wait(wait)
                        continue
                if reset_to is None and self._steps_requested:
                    self._steps_requested -= 1
                speed = self.speed
            if reset_to is not None:
                self._do_reset(reset_to)
                next_time = time.monotonic()
                continue
            episode = self.episode
            if episode is None or episode.done:
                continue
            t0 = time.monotonic()
            try:
                new = frame_mod.step_frame(episode)
            except Exception as exc:  # noqa: BLE001
                traceback.print_exc()
                self._say(f"the episode stopped: {type(exc).__name__}: {exc}")
                with self.lock:
                    self.playing = False
                continue
            with self.lock:
                if episode is not self.episode:
                    continue
                self.frames.append(new)
                self.index = len(self.frames) - 1
                self.decisions += 1
                self.decision_seconds += time.monotonic() - t0
                self.lock.notify_all()
            self._emit(new)
            next_time = max(next_time + CONTROL_DT / speed, time.monotonic() - CONTROL_DT)
            if episode.done:
                m = episode.metrics()
                self._say(f"episode over: {m.steps} steps, reward {m.reward:.2f}, {m.collisions} collisions, "
                          f"{m.distance_m:.1f} m")
                with self.lock:
                    self.playing = False
                if self.record_path:
                    self._autosave()


def default_record_name(config: SessionConfig) -> str:
    from pathlib import Path

    return f"viz-{Path(config.map).stem}-{config.route}-seed{config.seed}.npz"


class ReplaySession(_SessionThread):
    """A recorded episode, shown frame by frame, played back at the control rate.

    Args:
        replay: the recording.
        on_frame: ``on_frame(session, frame)`` whenever the shown frame changes.
    """

    thread_name = "leader-viz-replay"

    def __init__(self, replay: frame_mod.Replay, on_frame: Callable | None = None):
        self.lock = threading.Condition()
        self.replay = replay
        self.frames = replay.frames
        self.index = 0
        self.speed = 1.0
        self.playing = False
        self.on_frame = on_frame
        self.planner_used = replay.meta.get("planner", "?")
        self.notice = ""
        self._stop = False
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        super().start()
        self.seek(0)

    def stop(self, timeout: float = 5.0) -> None:
        self._stop_thread(timeout)

    def play(self) -> None:
        with self.lock:
            if self.index >= len(self.frames) - 1:
                self.index = -1
            self.playing = True
            self.lock.notify_all()

    def pause(self) -> None:
        with self.lock:
            self.playing = False

    def set_speed(self, speed: float) -> None:
        if not (np.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be positive, not {speed!r}")
        with self.lock:
            self.speed = float(speed)

    def seek(self, index: int) -> None:
        """Show frame ``index`` (clamped to the recording)."""
        with self.lock:
            self.index = int(np.clip(index, 0, len(self.frames) - 1))
            frame = self.frames[self.index]
        if self.on_frame is not None:
            try:
                self.on_frame(self, frame)
            except Exception:  # noqa: BLE001
                traceback.print_exc()

    def step_once(self) -> None:
        self.pause()
        self.seek(self.index + 1)

    def current(self) -> Frame | None:
        with self.lock:
            return self.frames[self.index]

    def snapshot(self) -> tuple[list[Frame], int]:
        with self.lock:
            return self.frames, self.index

    def _run(self) -> None:
        while True:
            with self.lock:
                while not (self._stop or self.playing):
                    self.lock.wait()
                if self._stop:
                    return
                self.lock.wait(CONTROL_DT / self.speed)
                if self._stop:
                    return
                if not self.playing:
                    continue
                nxt = self.index + 1
                if nxt >= len(self.frames):
                    self.playing = False
                    continue
            self.seek(nxt)
