"""The evaluation protocol: jobs, seeds, worker processes or Ray, and the resumable run log.

A protocol is ``runs`` episodes per planner, spread evenly over the held-out
routes of its scenes (run ``k`` drives route ``k mod R`` of the R routes, in
scene order then file order) with seed ``seed_base + k``. Every planner drives
run ``k`` from the same seed, so the crowd starts the same for all of them and
their differences can also be compared run by run.

Each finished run is one JSON line appended to ``OUT/runs.jsonl`` (flushed and
fsynced) under its key ``(planner, map, route, run)``. A killed evaluation is
resumed by running the same command again: done keys are skipped, a truncated
last line is cut off before anything is appended, and the settings that change
what a run means (steps, trials, crowd, seeds, checkpoint) are kept in
``OUT/config.json`` and must match.

    jobs = make_jobs(ProtocolConfig(planners=("uniform", "ttc"), runs=30), project_scenes())
    run_protocol(jobs, config, Path("results/x"), workers=2)
"""

from __future__ import annotations

import json
import os
import sys
import time
import warnings
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Callable, Iterable

from leader import workers as workers_mod
from sim2d import crowd as crowd_mod

PROJECT_MAPS = ("magic", "meskel", "highway")
# Held-out seeds start far from the small seeds that training and the benches use.
SEED_BASE = 10_000
# The rare-event stress set: the held-out routes with the crowd's rare behaviours
# made common (the scenes' defaults are 0.05, 0.05, 0.1 and 0.1).
STRESS_CROWD = crowd_mod.STRESS_OVERRIDES
# The contested set: the same routes with a crowd where knowing the hidden state is worth something.
CONTESTED_CROWD = crowd_mod.CONTESTED_OVERRIDES
RUNS_FILE = "runs.jsonl"
CONFIG_FILE = "config.json"
ERRORS_FILE = "errors.jsonl"


@dataclass(frozen=True)
class SceneRef:
    """A scene that worker processes can load by themselves.

    Attributes:
        key: the map's name in keys and tables (``magic``, ``summit-magic``).
        source: a project scene name (``maps/NAME.toml``) or a scene file path.
    """

    key: str
    source: str

    def load(self):
        return _load_scene(self.source)


@lru_cache(maxsize=None)
def _load_scene(source: str):
    # One Scene per process and source, so its lane graph is read once.
    from sim2d.scene import resolve_scene

    return resolve_scene(source)


def project_scenes(names: Iterable[str] = PROJECT_MAPS) -> list[SceneRef]:
    """References to scenes by project scene name or scene file path (``magic``, ``my/crossing.toml``).

    A project scene is keyed by its name; a scene file by the ``name`` inside
    it and referred to by its absolute path, so that worker processes find it
    from any folder.

    Raises:
        MapError: a scene file that is missing or malformed, or an unknown name.
        ValueError: two scenes with the same key.
    """
    from sim2d.scene import is_scene_path, load_scene

    refs = []
    for n in names:
        if is_scene_path(n):
            path = Path(n).resolve()
            refs.append(SceneRef(load_scene(path).name, str(path)))
        else:
            refs.append(SceneRef(n, n))
    keys = [r.key for r in refs]
    twice = sorted({k for k in keys if keys.count(k) > 1})
    if twice:
        raise ValueError(f"two scenes are both named {', '.join(twice)}; give each scene file its own name")
    return refs


@dataclass(frozen=True)
class ProtocolConfig:
    """One evaluation protocol.

    Attributes:
        planners: planner names of :data:`leader.attention.PLANNERS`.
        runs: episodes per planner, spread evenly over the routes.
        steps: decisions per episode at most (3 per second); an episode also
            ends at its route's goal.
        trials: the IS-DESPOT trial budget of every decision (the same for
            every planner; a trial count, not a time, so that the result does
            not depend on the machine's load).
        crowd: crowd settings merged onto each route's own (``CrowdConfig``
            fields), as sorted (name, value) pairs.
        seed_base: run ``k`` has seed ``seed_base + k``.
        checkpoint: the LEADER checkpoint, or None for the shipped one.
        rl_checkpoints: (planner, checkpoint) of every RL policy planner listed (``esac``, ``smbpo``:
            ``leader train-rl`` checkpoints or run folders), sorted by planner.
        split: which routes of each scene (``test``: the held-out ones).
        name: the set's name in the log (``main``, ``stress``, ``summit``).
        light_rollouts: every planner's rollouts step the light crowd
            (:attr:`leader.driving.loop.DriveConfig.light_rollouts`).
        searches: independent searches per decision, each with the trial budget
            (:attr:`leader.despot.config.PlannerConfig.searches`).
        scenarios: the planners' scenarios per search, K (None: the planner's own,
            :data:`leader.driving.planner.LEADER_PLANNER`'s 5); on the same trial budget, more
            scenarios sample the hidden state more finely.
    """

    planners: tuple[str, ...] = ("uniform", "ttc", "leader")
    runs: int = 400
    steps: int = 120
    trials: int = 50
    crowd: tuple[tuple[str, float], ...] = ()
    seed_base: int = SEED_BASE
    checkpoint: str | None = None
    rl_checkpoints: tuple[tuple[str, str], ...] = ()
    split: str = "test"
    name: str = "main"
    light_rollouts: bool = False
    searches: int = 1
    scenarios: int | None = None

    def __post_init__(self):
        if not self.planners:
            raise ValueError("at least one planner")
        from leader import attention

        for p in self.planners:
            attention.planner(p)  # an unknown name fails here
        if len(set(self.planners)) != len(self.planners):
            raise ValueError("a planner is listed twice")
        given = dict(self.rl_checkpoints)
        for name in given:
            if not attention.planner(name).policy:
                raise ValueError(f"--rl-checkpoint {name}=...: {name} is not an RL policy planner "
                                 f"(those are {', '.join(p.name for p in attention.PLANNERS if p.policy)})")
        for p in self.planners:
            if attention.planner(p).policy and p not in given:
                raise ValueError(f"planner {p} drives a trained policy: give its checkpoint with "
                                 f"--rl-checkpoint {p}=RUN/last.pt")
        if self.runs < 1 or self.steps < 1 or self.trials < 1 or self.searches < 1:
            raise ValueError("runs, steps, trials and searches must be at least 1")
        if self.scenarios is not None and not 1 <= self.scenarios <= 500:
            raise ValueError(f"scenarios must be between 1 and 500, not {self.scenarios}")
        if self.seed_base < 0:
            raise ValueError("seed_base must be non-negative")
        if self.crowd:
            from sim2d.crowd import CrowdConfig

            CrowdConfig.from_table(dict(self.crowd))  # unknown names and bad values fail here

    def settings(self) -> dict:
        """What a run's result depends on besides its key; must match on resume."""
        settings = dict(steps=self.steps, trials=self.trials, crowd=dict(self.crowd), seed_base=self.seed_base,
                        checkpoint=self.checkpoint, split=self.split)
        if self.rl_checkpoints:  # only then, so that the logs of attention planners read as before
            settings["rl_checkpoints"] = dict(self.rl_checkpoints)
        if self.light_rollouts:  # only then, so that the logs before it read as before
            settings["light_rollouts"] = True
        if self.searches != 1:  # the same
            settings["searches"] = self.searches
        if self.scenarios is not None:  # the same
            settings["scenarios"] = self.scenarios
        return settings

    def checkpoint_of(self, planner: str) -> str | None:
        """The checkpoint a planner's jobs load: its RL checkpoint for a policy, else LEADER's."""
        return dict(self.rl_checkpoints).get(planner, self.checkpoint)


def crowd_pairs(overrides: dict | None) -> tuple[tuple[str, float], ...]:
    return tuple(sorted((str(k), float(v)) for k, v in (overrides or {}).items()))


@dataclass(frozen=True)
class Job:
    """One episode of the protocol (picklable: workers build everything from it)."""

    planner: str
    scene: SceneRef
    route: str
    run: int
    seed: int
    steps: int
    trials: int
    crowd: tuple[tuple[str, float], ...] = ()
    checkpoint: str | None = None
    set_name: str = "main"
    light_rollouts: bool = False
    searches: int = 1
    scenarios: int | None = None

    @property
    def key(self) -> tuple[str, str, str, int]:
        return (self.planner, self.scene.key, self.route, self.run)


def route_table(scenes: list[SceneRef], split: str = "test") -> list[tuple[SceneRef, str]]:
    """(scene, route name) of every route of ``split``, in scene order then file order."""
    table = [(s, r.name) for s in scenes for r in s.load().routes_for(split)]
    if not table:
        raise ValueError(f"the scenes have no {split!r} routes")
    return table


def make_jobs(config: ProtocolConfig, scenes: list[SceneRef]) -> list[Job]:
    """The protocol's episodes, run index first so that any prefix covers the routes and planners evenly."""
    routes = route_table(scenes, config.split)
    jobs = []
    for k in range(config.runs):
        scene, route = routes[k % len(routes)]
        for planner in config.planners:
            jobs.append(Job(planner=planner, scene=scene, route=route, run=k, seed=config.seed_base + k,
                            steps=config.steps, trials=config.trials, crowd=config.crowd,
                            checkpoint=config.checkpoint_of(planner), set_name=config.name,
                            light_rollouts=config.light_rollouts, searches=config.searches,
                            scenarios=config.scenarios))
    return jobs


# ---------------------------------------------------------------------- one episode
# (planner, trials, checkpoint) already run once in this process: the first
# decision of a process loads the compiled search, which is not a decision's cost.
_WARM: set = set()


def job_episode(job: Job, steps: int):
    """The episode a job drives, capped at ``steps`` decisions (the same seed, route and crowd every time).

    An RL policy planner (``esac``, ``smbpo``) drives :class:`leader.rl.policy.PolicyEpisode`: the
    same world through the Gymnasium environment, scored with the same metrics.
    """
    from leader.attention import make_attention, planner
    from leader.driving.loop import DriveConfig, Episode

    scene = job.scene.load()
    route = scene.route(job.route)
    crowd = {**scene.crowd_for(route), **dict(job.crowd)} if job.crowd else None
    config = DriveConfig(max_steps=steps, light_rollouts=job.light_rollouts).with_trials(job.trials).with_searches(
        job.searches)
    if job.scenarios is not None:
        config = config.with_scenarios(job.scenarios)
    spec = planner(job.planner)
    if spec.policy:
        from leader.rl.policy import PolicyEpisode

        policy = _rl_policy(job.planner, job.checkpoint)
        return PolicyEpisode(scene, route, policy, config, seed=job.seed, crowd=crowd)
    attention = make_attention(job.planner, seed=job.seed, checkpoint=job.checkpoint, evaluation=True)
    episode = planner(job.planner).episode_class() or Episode
    return episode(scene, route, attention, config, seed=job.seed, crowd=crowd)


@lru_cache(maxsize=4)
def _rl_policy(name: str, checkpoint: str):
    # One policy per process and checkpoint: it acts deterministically and keeps no state between episodes.
    from leader.attention import planner

    return planner(name).constructor()(seed=0, checkpoint=checkpoint)


@lru_cache(maxsize=None)
def _file_digest(path: str, mtime_ns: int) -> str:
    import hashlib

    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()[:16]


def checkpoint_digest(checkpoint: str | None) -> str:
    """The first 16 hex digits of the SHA-256 of a checkpoint file or run folder's (None: LEADER's shipped one)."""
    from leader.learning.shipped import SHIPPED

    path = Path(checkpoint) if checkpoint else SHIPPED
    if path.is_dir():
        path = path / "last.pt"
    return _file_digest(str(path), path.stat().st_mtime_ns)


def run_job(job: Job) -> dict:
    """Drive one episode; its log line (key, seed, settings, metrics, wall time).

    LEADER's lines and the RL policies' also name the checkpoint by its digest,
    so that runs of two checkpoints are never mixed up unnoticed.
    """
    from leader.attention import planner

    extra = {}
    spec = planner(job.planner)
    learned = spec.learned or spec.policy
    if learned:
        import torch

        torch.set_num_threads(1)
    warm = (job.planner, job.trials, job.checkpoint)
    if warm not in _WARM:
        job_episode(job, 2).run()
        _WARM.add(warm)
    t0 = time.perf_counter()
    metrics = job_episode(job, job.steps).run()
    wall = time.perf_counter() - t0
    if spec.policy:
        from leader.rl.policy import checkpoint_file

        extra["checkpoint_sha256"] = checkpoint_digest(str(checkpoint_file(job.checkpoint, job.planner)))
    elif learned:
        extra["checkpoint_sha256"] = checkpoint_digest(job.checkpoint)
    return dict(set=job.set_name, planner=job.planner, map=job.scene.key, route=job.route, run=job.run,
                seed=job.seed, max_steps=job.steps, trials=job.trials, **metrics.to_dict(),
                route_length_m=round(route_length(job.scene.source, job.route), 1),
                wall_s=round(wall, 3), pid=os.getpid(), **extra)


@lru_cache(maxsize=64)
def route_length(source: str, route: str) -> float:
    """The length [m] of a scene's route (its reference path start -> goal), ``source`` as in :class:`SceneRef`."""
    scene = _load_scene(source)
    return float(scene.route_path(scene.route(route)).length)


# ---------------------------------------------------------------------- the run log
def row_key(row: dict) -> tuple[str, str, str, int]:
    return (str(row["planner"]), str(row["map"]), str(row["route"]), int(row["run"]))


class RunLog:
    """``runs.jsonl``: one JSON object per finished run, appended and fsynced."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)

    def read(self) -> list[dict]:
        """The runs logged, each key once (the first line wins); a truncated last line is ignored."""
        if not self.path.is_file():
            return []
        data = self.path.read_bytes()
        lines = data.split(b"\n")
        rows, seen = [], set()
        for i, line in enumerate(lines):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
                key = row_key(row)
            except (ValueError, KeyError, TypeError):
                if i == len(lines) - 1:  # no newline after it: a write cut short
                    continue
                warnings.warn(f"{self.path}:{i + 1}: not a run record, skipped")
                continue
            if key not in seen:
                seen.add(key)
                rows.append(row)
        return rows

    def done_keys(self) -> set:
        return {row_key(r) for r in self.read()}

    def repair(self) -> None:
        """Cut a partial last line (a kill in mid-write) so that the next append starts a fresh line."""
        if not self.path.is_file():
            return
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):
            with open(self.path, "r+b") as f:
                f.truncate(data.rfind(b"\n") + 1)
                f.flush()
                os.fsync(f.fileno())

    def append(self, row: dict) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "ab") as f:
            f.write((json.dumps(row, sort_keys=False) + "\n").encode())
            f.flush()
            os.fsync(f.fileno())


def check_settings(out: Path, config: ProtocolConfig) -> None:
    """Record the protocol's settings in ``OUT/config.json``, or check them against the ones there.

    Raises:
        ValueError: ``OUT`` holds runs made with other settings.
    """
    path = out / CONFIG_FILE
    mine = config.settings()
    if path.is_file():
        theirs = json.loads(path.read_text())
        diff = {k: (theirs.get(k), v) for k, v in mine.items() if theirs.get(k) != v}
        if diff:
            what = ", ".join(f"{k}: {a!r} there, {b!r} now" for k, (a, b) in diff.items())
            raise ValueError(f"{out} holds runs made with other settings ({what}); use the same settings "
                             "to resume, or another --out")
        return
    out.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(dict(set=config.name, **mine), indent=2) + "\n")
    os.replace(tmp, path)


@dataclass
class Outcome:
    """What :func:`run_protocol` did."""

    done_before: int = 0
    ran: int = 0
    failed: list = field(default_factory=list)
    wall_s: float = 0.0


def run_protocol(jobs: list[Job], config: ProtocolConfig, out: str | os.PathLike, workers: int = 2,
                 ray_address: str | None = None, progress: bool = True,
                 on_row: Callable[[dict], None] | None = None) -> Outcome:
    """Run the jobs not yet in ``OUT/runs.jsonl`` and append each result as it finishes.

    Args:
        jobs: from :func:`make_jobs`.
        config: the protocol (its settings are checked against ``OUT/config.json``).
        out: the output folder.
        workers: worker processes ("spawn" context); 0 runs in this process.
        ray_address: run on Ray instead (``local`` starts a local Ray with
            ``workers`` CPUs; otherwise the address of a running cluster).
        progress: show a tqdm bar on stderr.
        on_row: called with each new log line.

    A job that raises is logged to ``OUT/errors.jsonl`` and left out; the
    others go on.
    """
    from tqdm import tqdm

    out = Path(out)
    check_settings(out, config)
    log = RunLog(out / RUNS_FILE)
    log.repair()
    done = log.done_keys()
    todo = [j for j in jobs if j.key not in done]
    outcome = Outcome(done_before=len(jobs) - len(todo))
    bar = tqdm(total=len(jobs), initial=outcome.done_before, desc=f"eval {config.name}", file=sys.stderr,
               disable=not progress, smoothing=0.05, dynamic_ncols=True)
    collisions: dict[str, int] = {}

    def finished(job: Job, row: dict | None, error: BaseException | None) -> None:
        if error is not None:
            outcome.failed.append(job.key)
            err = dict(key=list(job.key), error=f"{type(error).__name__}: {error}")
            with open(out / ERRORS_FILE, "a") as f:
                f.write(json.dumps(err) + "\n")
            print(f"leader eval: run {job.key} failed: {err['error']}", file=sys.stderr)
        else:
            log.append(row)
            outcome.ran += 1
            collisions[job.planner] = collisions.get(job.planner, 0) + int(row["collisions"])
            if on_row is not None:
                on_row(row)
        bar.update(1)
        bar.set_postfix_str(" ".join(f"{p}:{c}col" for p, c in collisions.items()))

    t0 = time.perf_counter()
    try:
        if ray_address:
            _run_ray(todo, ray_address, workers, finished)
        elif workers == 0:
            for job in todo:
                try:
                    row = run_job(job)
                except Exception as exc:  # noqa: BLE001 - logged, the protocol goes on
                    finished(job, None, exc)
                else:
                    finished(job, row, None)
        else:
            _run_pool(todo, workers, finished)
    finally:
        bar.close()
        outcome.wall_s = time.perf_counter() - t0
    return outcome


def _episode_runner():
    return run_job


def _run_pool(jobs: list[Job], workers: int, finished) -> None:
    if not jobs:
        return
    pool = workers_mod.WorkerPool(workers, _episode_runner, name="leader-eval")
    try:
        # A few jobs in flight per worker, not all of them: a kill loses little
        # queued work, and results land in the log in roughly run order.
        queue = list(reversed(range(len(jobs))))
        while queue or any(pool.pending):
            for i in range(pool.num_workers):
                while queue and pool.pending[i] < 2:
                    k = queue.pop()
                    pool.submit(i, jobs[k], tag=k)
            for answer in pool.answers():
                if isinstance(answer.result, workers_mod.Failed):
                    finished(jobs[answer.tag], None, answer.result.error)
                else:
                    finished(jobs[answer.tag], answer.result, None)
    finally:
        pool.close()


def _run_ray(jobs: list[Job], address: str, workers: int, finished) -> None:
    if not jobs:
        return
    import ray

    workers_mod.single_threaded_children()
    if address == "local":
        ray.init(address="local", num_cpus=max(workers, 1), include_dashboard=False, log_to_driver=False,
                 ignore_reinit_error=True)
    else:
        ray.init(address=address, log_to_driver=False, ignore_reinit_error=True)
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(run_job)
        pending = {remote.remote(j): j for j in jobs}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                job = pending.pop(ref)
                try:
                    row = ray.get(ref)
                except Exception as exc:  # noqa: BLE001 - a task error carries the worker's exception
                    finished(job, None, exc)
                else:
                    finished(job, row, None)
    finally:
        ray.shutdown()

