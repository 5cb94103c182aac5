"""Planner actors: the closed loop with the current generator, producing replay samples.

An actor drives episodes of the training routes (:class:`leader.driving.loop.Episode`)
with a fixed trial budget and returns, per decision, the encoded sample the
learner consumes: b, z, the intention mask, the q the planner used, its V-hat,
and the GRU states the generator and the critic had *before* that step.

GRU states. The actor runs the generator (to get q, or only to advance its
history in warm-up, when the planner is given uniform q) and the critic
forward at every step, so it knows both networks' hidden states along the
episode; each sample stores the two states the step started from. The
learner replays single steps from those stored states (truncated
backpropagation of length one): the states were computed by the actor's copy
of the networks, which lags the learner's by up to one weight refresh.

Counterfactual decisions. At every ``counterfactual_every``-th decision of an
episode (t = 0, n, 2n, ...) the actor plans again from the same (b, z) and
the same random stream (a copy of the planner's generator taken before the
real plan, one fresh copy per alternative, so every alternative draws the
same random numbers) under a few other q's (:data:`ALTERNATIVES`). With the
closed-loop signal (``signal="rollout"``), each q of the decision, the real
one included, is scored instead by a fork of the episode from the state
before the decision, driven ``rollout_horizon`` decisions with that q first and
the actor's own attention after it
(:mod:`leader.learning.closed_loop_signal`); the rows' values are then the
forks' costs (minus their returns), and the real q's row joins the
alternatives' (it is what the critic's level is fitted on: the on-policy
rows keep V-hat, which this signal's critic does not read). Each
alternative is one more row that shares the real sample's b, z, mask and both
GRU states, and differs in q and V-hat: the critic sees how V-hat changes
with q at a fixed state. The executed action stays the real plan's, and no
real stream (world, planner, generator noise) is touched, so the episode is
the one it would be without them. An alternative equal to the real q is not
planned. Every ``holdout_every``-th such group of an episode (from an offset
drawn from the episode's stream) is held out: its real row and its
alternatives go to the critic check, never to training.

Backends, one interface (``submit`` a request of up to ``num_steps`` steps to
an idle actor, ``poll`` for finished requests, ``close``):

- :class:`InProcessActors`: the actors run in this process, one after another,
  when polled; deterministic (tests, debugging, exact resume).
- :class:`ProcessActors`: one local process per actor (a
  :class:`leader.workers.WorkerPool`; each process loads the numba kernels
  from their on-disk cache once and keeps its compiled planner across
  episodes).
- :class:`RayActors`: the same actor class as Ray actors on a Ray cluster
  (``ray.init(address=...)``) or on a local one already started.

A request stops early at the end of an episode, so a backend is at an episode
boundary whenever every actor's last request said so: the in-process trainer
checkpoints only there, which makes a resumed run repeat an uninterrupted one.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field

import numpy as np
import torch

from leader import workers as workers_mod
from leader.learning.encoding import encode_belief, encode_obs, intention_mask
from leader.learning.networks import Critic, Generator, NetConfig
from leader.learning.replay import FIELDS, GROUP_FIELDS, PAIR_FIELDS

SIGNALS = ("vhat", "rollout")
"""What a counterfactual row's value is: the planner's V-hat (the paper's), or the closed-loop signal's cost."""

ALTERNATIVES = ("uniform", "generator", "ttc", "resample", "mix")
"""The alternative q's of a counterfactual decision: uniform; G's q at this step (the real q once
warm-up is over, so not planned again then); TTC's; G's q from the same GRU state with fresh noise
eps; and G's q mixed half-way toward uniform."""


@dataclass(frozen=True)
class ActorSpec:
    """What every actor needs to know (picklable; sent to actor processes).

    Attributes:
        maps: project scene names or scene file paths whose routes the actor drives.
        split: ``train`` or ``test`` routes.
        trials: planner trial budget per decision.
        max_episode_steps: an episode's length cap [decisions].
        net: network sizes.
        seed: the run's seed; episode k of actor i draws from SeedSequence([seed, i, k]).
        counterfactual_every: plan the alternatives at every this many decisions of an episode (0: never).
        alternatives: which of :data:`ALTERNATIVES`, in this order.
        holdout_every: hold out every this many counterfactual groups of an episode (0: none).
        holdout_replans: searches per q of a held-out group: the real plan's stream and this many
            minus one streams of their own, shared by the group's q's; the group's values are the
            means (1: the one search; more: the critic check reads less search noise).
        crowd: crowd settings merged onto every route's own, as (name, value) pairs (none: the routes'
            own crowds).
        light_rollouts: the planner's light rollouts (:attr:`leader.driving.loop.DriveConfig.light_rollouts`).
        signal: what a counterfactual row's value is (:data:`SIGNALS`).
        rollout_horizon: with ``signal="rollout"``, decisions each fork drives.
    """

    maps: tuple[str, ...]
    split: str
    trials: int
    max_episode_steps: int
    net: NetConfig
    seed: int
    counterfactual_every: int = 0
    alternatives: tuple[str, ...] = ("uniform", "generator", "ttc", "resample")
    holdout_every: int = 0
    holdout_replans: int = 1
    crowd: tuple[tuple[str, float], ...] = ()
    light_rollouts: bool = False
    signal: str = "vhat"
    rollout_horizon: int = 12

    def __post_init__(self):
        if self.signal not in SIGNALS:
            raise ValueError(f"signal must be one of {', '.join(SIGNALS)}, not {self.signal!r}")
        if self.rollout_horizon < 1:
            raise ValueError(f"rollout_horizon must be at least 1 decision, not {self.rollout_horizon}")
        unknown = [a for a in self.alternatives if a not in ALTERNATIVES]
        if unknown:
            raise ValueError(f"unknown counterfactual q {unknown}: choose from {', '.join(ALTERNATIVES)}")
        if self.counterfactual_every < 0 or self.holdout_every < 0:
            raise ValueError("counterfactual_every and holdout_every must be non-negative")
        if self.holdout_replans < 1:
            raise ValueError(f"holdout_replans must be at least 1, not {self.holdout_replans}")


@dataclass
class ActorResult:
    """What one request returns.

    Attributes:
        actor: the actor's index.
        samples: one array per replay field, rows in step order (held-out decisions left out), with
            ``q_ttc`` (TTC's q at warm-up steps, zeros after).
        counterfactual: the :data:`FIELDS` and :data:`PAIR_FIELDS` (the real plan's q and V-hat), one row per
            alternative q of the decisions not held out.
        heldout: the held-out groups' rows (real and alternatives), with :data:`GROUP_FIELDS` and
            ``diff_var`` (the critic check's ceiling); ``group`` numbers this request's groups from 0.
        steps: decisions taken.
        episodes: metrics of the episodes finished in this request (dicts).
        at_boundary: True if the request ended at an episode's end.
        version: the weight version the request planned with (the trainer logs how many
            versions it was behind the learner's: ``actor_lag``).
        plan_seconds: wall time spent stepping, counterfactual planning included [s].
        plans: planner searches (one per decision and one per alternative planned).
        counterfactual_seconds: wall time of the alternatives' searches [s].
    """

    actor: int
    samples: dict[str, np.ndarray]
    steps: int
    episodes: list[dict] = field(default_factory=list)
    at_boundary: bool = False
    version: int = -1
    plan_seconds: float = 0.0
    counterfactual: dict[str, np.ndarray] = field(default_factory=dict)
    heldout: dict[str, np.ndarray] = field(default_factory=dict)
    plans: int = 0
    counterfactual_seconds: float = 0.0


class _ActorAttention:
    """The generator's attention, or uniform q while keeping the generator's history (warm-up).

    With a generator over behaviours too, :meth:`attend` gives both; in warm-up the behaviour
    proposal is the behaviour belief (a uniform one would oversample every agent's rare behaviours
    at once, and the scenarios' weights are products over the agents). :attr:`generator_q` is G's
    q of the step, (N, M), or with behaviours (N, M + B).
    """

    name = "actor"

    def __init__(self, learned, uniform: bool):
        from leader.attention import UniformAttention

        self.learned = learned
        self.uniform = UniformAttention() if uniform else None
        self.behaviour_q = self._behaviour_q if learned.behaviour_q is not None else None

    def reset(self) -> None:
        self.learned.reset()

    def __call__(self, belief, obs):
        self.generator_q = q = self.learned(belief, obs)
        return self.uniform(belief, obs) if self.uniform is not None else q

    def attend(self, belief, behaviour_belief, obs):
        q, q_beh = self.learned.attend(belief, behaviour_belief, obs)
        self.generator_q = np.concatenate([q, q_beh], axis=1)
        if self.uniform is None:
            return q, q_beh
        return self.uniform(belief, obs), behaviour_proposal(behaviour_belief, obs)

    def _behaviour_q(self, behaviour_belief, obs):
        raise RuntimeError("the actors' attention gives its behaviour proposal through attend()")


def behaviour_proposal(behaviour_belief: np.ndarray, obs) -> np.ndarray:
    """The behaviour belief as a proposal: normalised on the observed agents, zero elsewhere."""
    from leader.attention import normalise

    b = np.asarray(behaviour_belief, dtype=np.float64)
    return normalise(b, np.broadcast_to(obs.exo_valid[:, None], b.shape))


def with_behaviour_belief(q: np.ndarray, rec) -> np.ndarray:
    """A hand-made q over intentions (N, M), with the behaviour belief as its behaviour proposal
    (N, M + B) where decision ``rec`` has behaviours; else ``q`` itself."""
    if rec.behaviour is None:
        return q
    return np.concatenate([q, behaviour_proposal(rec.behaviour[0], rec.obs)], axis=1)


def joint_q(rec) -> np.ndarray:
    """A decision's q as the learner sees it: (N, M), or with behaviours (N, M + B), the behaviour
    proposal after the intentions."""
    return rec.q if rec.behaviour is None else np.concatenate([rec.q, rec.behaviour[1]], axis=1)


def plan_with(planner, rec, q: np.ndarray, rng: np.random.Generator):
    """Decision ``rec`` planned under ``q`` (N, M), or (N, M + B): intentions, then the behaviour
    proposal, with the decision's behaviour belief."""
    m = rec.q.shape[1]
    if q.shape[1] == m:
        return planner.plan(rec.obs, rec.belief, q, rng)
    return planner.plan(rec.obs, rec.belief, q[:, :m], rng, behaviour=(rec.behaviour[0], q[:, m:]))


class PlannerActor:
    """One planner actor: episodes of random training routes with the current generator."""

    def __init__(self, spec: ActorSpec, actor_id: int, episodes_done: int = 0):
        from leader.attention import TTCAttention
        from leader.learning.learned_attention import LearnedAttention
        from sim2d.scene import resolve_scene

        torch.set_num_threads(1)
        self.spec = spec
        self.actor_id = int(actor_id)
        self.scenes = {name: resolve_scene(name) for name in spec.maps}
        self.routes = [(name, r) for name in spec.maps for r in self.scenes[name].routes_for(spec.split)]
        if not self.routes:
            raise ValueError(f"no {spec.split} routes in maps {spec.maps}")
        self.generator = Generator(spec.net).eval()
        self.critic = Critic(spec.net).eval()
        self.learned = LearnedAttention(self.generator, seed=0)
        self.episodes_started = int(episodes_done)
        self.version = -1
        self.episode = None
        self._episode_info: dict = {}
        self._h_critic = self.critic.initial_state()
        self._ttc = TTCAttention()

    def set_weights(self, weights: dict[str, np.ndarray], version: int) -> None:
        """Load ``generator.*`` and ``critic.*`` arrays (the learner's current networks)."""
        for prefix, module in (("generator.", self.generator), ("critic.", self.critic)):
            module.load_state_dict({k[len(prefix):]: torch.from_numpy(np.asarray(v)) for k, v in weights.items()
                                    if k.startswith(prefix)})
        self.version = int(version)

    def _start_episode(self, warmup: bool) -> None:
        from leader.driving.loop import DriveConfig, Episode

        k = self.episodes_started
        rng = np.random.default_rng(np.random.SeedSequence([self.spec.seed, self.actor_id, k]))
        map_name, route = self.routes[int(rng.integers(len(self.routes)))]
        episode_seed = int(rng.integers(2**31 - 1))
        self.learned.set_seed(int(rng.integers(2**31 - 1)))
        # Drawn after the draws above, which stay what they were before counterfactual decisions existed.
        self._holdout_offset = int(rng.integers(max(self.spec.holdout_every, 1)))
        self._cf_noise = torch.Generator().manual_seed(int(rng.integers(2**31 - 1)))
        self._replan_seed = int(rng.integers(2**31 - 1))
        config = dataclasses.replace(DriveConfig().with_trials(self.spec.trials),
                                     max_steps=self.spec.max_episode_steps, light_rollouts=self.spec.light_rollouts)
        self.attention = _ActorAttention(self.learned, warmup)
        scene = self.scenes[map_name]
        crowd = {**scene.crowd_for(route), **dict(self.spec.crowd)} if self.spec.crowd else None
        self.episode = Episode(scene, route, self.attention, config, seed=episode_seed, crowd=crowd)
        self._h_critic = self.critic.initial_state()
        self._episode_info = dict(actor=self.actor_id, actor_episode=k, map=map_name, route=route.name,
                                  seed=episode_seed, phase="warmup" if warmup else "learned",
                                  version=self.version)
        self.episodes_started += 1

    def __call__(self, request: dict) -> ActorResult:
        """One request as a worker process serves it: ``run(**request)``."""
        return self.run(**request)

    @torch.no_grad()
    def run(self, num_steps: int, warmup: bool, weights: dict | None = None, version: int | None = None
            ) -> ActorResult:
        """Up to ``num_steps`` decisions, stopping early at an episode's end.

        Args:
            num_steps: the most decisions to take.
            warmup: plan with uniform q in episodes started by this request.
            weights, version: new network weights to load first, if any.
        """
        import time

        if weights is not None:
            self.set_weights(weights, version)
        t0 = time.perf_counter()
        every, holdout = self.spec.counterfactual_every, self.spec.holdout_every
        rows, counterfactual, heldout = [], [], []
        episodes = []
        at_boundary = False
        decisions, plans, cf_seconds = 0, 0, 0.0
        for _ in range(int(num_steps)):
            if self.episode is None:
                self._start_episode(warmup)
            ep = self.episode
            t = len(ep.records)
            due = every > 0 and t % every == 0
            forks = self.spec.signal == "rollout"
            stream = copy.deepcopy(ep.plan_rng) if due and not forks else None
            base = ep.fork() if due and forks else None  # the state before the decision, for the forks
            rec = ep.step()
            decisions += 1
            plans += 1
            num_behaviours = self.spec.net.num_behaviours
            b = encode_belief(rec.belief, rec.obs, rec.behaviour[0] if num_behaviours else None)
            z = encode_obs(rec.obs)
            mask = intention_mask(rec.obs, num_behaviours)
            q_rec = joint_q(rec)
            h_gen = self.learned.h_before
            h_critic = self._h_critic
            _, self._h_critic = self.critic(torch.from_numpy(b)[None], torch.from_numpy(z)[None],
                                            torch.from_numpy(np.asarray(q_rec, np.float32))[None], h_critic)
            row = dict(b=b, z=z, mask=mask, q=q_rec, value=rec.value, h_gen=h_gen[0].numpy(),
                       h_critic=h_critic[0].numpy(), q_ttc=self._warm_start_target(rec))
            alts, scored = [], []
            if due:
                t1 = time.perf_counter()
                warm = self._episode_info["phase"] == "warmup"
                qs = self.alternatives(rec, b, z, mask, h_gen, ttc_q=row["q_ttc"] if warm else None)
                if forks:
                    cost, fork_plans = self._fork_costs(base, rec, [q_rec, *qs])
                    plans += fork_plans
                    # the real q's row, scored like the alternatives (no pair of its own: q_real zero)
                    scored = [dict(row, value=cost[0], q_real=np.zeros_like(q_rec), value_real=0.0)]
                    alts = [dict(row, q=q, value=c, q_real=q_rec, value_real=cost[0]) for q, c in zip(qs, cost[1:])]
                else:
                    alts = [dict(row, q=q, value=replan(ep.planner, stream, rec, q).value, q_real=q_rec,
                                 value_real=rec.value) for q in qs]
                    plans += len(alts)
                cf_seconds += time.perf_counter() - t1
            if alts and holdout > 0 and (t // every) % holdout == self._holdout_offset:
                group = len({r["group"] for r in heldout})
                t1 = time.perf_counter()
                rows_held, extra_plans = self._replanned_means(ep.planner, rec, t, [*(scored or [row]), *alts], base)
                plans += extra_plans
                cf_seconds += time.perf_counter() - t1
                heldout += [dict(r, group=group, real=k == 0) for k, r in enumerate(rows_held)]
            else:
                rows.append(row)
                counterfactual += scored + alts
            if ep.done:
                episodes.append({**self._episode_info, **ep.metrics().to_dict()})
                self.episode = None
                at_boundary = True
                break
        return ActorResult(actor=self.actor_id, samples=_stack(rows, FIELDS + ("q_ttc",)), steps=decisions,
                           episodes=episodes, at_boundary=at_boundary, version=self.version, plan_seconds=time.perf_counter() - t0,
                           counterfactual=_stack(counterfactual, FIELDS + PAIR_FIELDS),
                           heldout=_stack(heldout, FIELDS + GROUP_FIELDS + ("diff_var",)), plans=plans,
                           counterfactual_seconds=cf_seconds)

    def _fork_costs(self, base, rec, qs: list[np.ndarray], plan_rng=None) -> tuple[list[float], int]:
        """Each q of ``qs`` at decision ``rec`` scored by a fork of ``base`` (the episode before that
        decision): q first, then a copy of the actor's attention, for ``rollout_horizon`` decisions.
        Returns the forks' costs (:func:`leader.learning.closed_loop_signal.critic_target`) and the
        searches they took. ``plan_rng``: a generator to copy for every fork's planner stream instead
        of the episode's."""
        from leader.learning import closed_loop_signal as signal

        config = signal.RolloutConfig(horizon=self.spec.rollout_horizon)
        m = rec.q.shape[1]
        costs, plans = [], 0
        for q in qs:
            score = signal.rollout(base, signal.FirstThen(q, copy.deepcopy(base.attention), m), config,
                                   None if plan_rng is None else copy.deepcopy(plan_rng))
            costs.append(signal.critic_target(score.ret))
            plans += score.steps
        return costs, plans

    def _replanned_means(self, planner, rec, t: int, rows: list[dict], base=None) -> tuple[list[dict], int]:
        """A held-out group's rows with each value the mean over ``holdout_replans`` searches, and the
        searches the extra ones took.

        Search r = 0 is the one the row has (the real plan's stream); r >= 1 draw from
        SeedSequence([episode's replan seed, t, r]), the same stream for every q of the group,
        so the group's differences stay paired by stream as with one search. The episode's
        own generator is not touched. With the closed-loop signal (``base``: the episode before
        the decision), each extra search is a fork per q with that planner stream.
        """
        extra = self.spec.holdout_replans - 1
        if extra == 0:
            return [dict(r, diff_var=np.nan) for r in rows], 0
        streams = [np.random.SeedSequence([self._replan_seed, t, r]) for r in range(1, extra + 1)]
        values, plans = [[r["value"] for r in rows]], 0  # searches x rows
        for s in streams:
            if base is not None:
                cost, n = self._fork_costs(base, rec, [r["q"] for r in rows], np.random.default_rng(s))
            else:
                cost, n = [plan_with(planner, rec, r["q"], np.random.default_rng(s)).value for r in rows], len(rows)
            values.append(cost)
            plans += n
        v = np.asarray(values, np.float64)
        # each row's difference from the group's real row (row 0), search by search: its spread is the noise
        diff_var = (v - v[:, :1]).var(axis=0, ddof=1)
        return [dict(r, value=float(m), diff_var=float(d)) for r, m, d in zip(rows, v.mean(axis=0), diff_var)], plans

    def _warm_start_target(self, rec) -> np.ndarray:
        """DESPOT-TTC's q at a warm-up episode's step (the warm start's target; with behaviours, the
        behaviour belief after it); zeros after warm-up."""
        if self._episode_info["phase"] != "warmup":
            return np.zeros_like(joint_q(rec))
        return with_behaviour_belief(self._ttc(rec.belief, rec.obs), rec)

    def alternatives(self, rec, b: np.ndarray, z: np.ndarray, mask: np.ndarray, h_gen: torch.Tensor,
                     ttc_q: np.ndarray | None = None) -> list[np.ndarray]:
        """The spec's alternative q's of decision ``rec`` (N, M), each unlike the real q.

        ``ttc_q``: TTC's q of this decision where the caller has it already (the warm start's target).
        """
        from leader.attention import UniformAttention

        generator_q = self.attention.generator_q
        real = joint_q(rec)
        out = []
        for kind in self.spec.alternatives:
            if kind == "uniform":
                q = with_behaviour_belief(UniformAttention()(rec.belief, rec.obs), rec)
            elif kind == "generator":
                q = generator_q
            elif kind == "ttc":
                q = with_behaviour_belief(self._ttc(rec.belief, rec.obs), rec) if ttc_q is None else ttc_q
            elif kind == "resample":
                eps = torch.randn(1, self.spec.net.noise_dim, generator=self._cf_noise)
                q = self.generator(torch.from_numpy(b)[None], torch.from_numpy(z)[None], eps,
                                   torch.from_numpy(mask)[None], h_gen)[0][0].numpy().astype(np.float64)
            else:  # mix
                q = 0.5 * generator_q + 0.5 * with_behaviour_belief(UniformAttention()(rec.belief, rec.obs), rec)
            if not np.array_equal(q, real):
                out.append(q)
        return out


def replan(planner, stream: np.random.Generator, rec, q: np.ndarray):
    """Decision ``rec`` planned again under ``q`` (N, M; with behaviours N, M + B) by its episode's
    ``planner``, from a fresh copy of ``stream``, the planner's generator as it was before the real plan:
    every alternative draws the real plan's random numbers, and ``stream`` itself is left as it is."""
    return plan_with(planner, rec, q, copy.deepcopy(stream))


_DTYPES = {"mask": np.bool_, "group": np.int64, "real": np.bool_}


def _stack(rows: list[dict], names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Rows of per-field values as one array per field (float32 unless :data:`_DTYPES` says otherwise)."""
    return {k: np.asarray([r[k] for r in rows], dtype=_DTYPES.get(k, np.float32)) for k in names}


class ActorError(RuntimeError):
    """An actor failed; the message carries its traceback."""


class InProcessActors:
    """Actors in this process, run one after another in submission order when polled."""

    def __init__(self, spec: ActorSpec, num_actors: int, episodes_done: list[int]):
        self.actors = [PlannerActor(spec, i, episodes_done[i]) for i in range(num_actors)]
        self._pending: list[tuple[int, dict]] = []

    def submit(self, actor: int, **request) -> None:
        self._pending.append((actor, request))

    def poll(self, timeout: float | None = None) -> list[ActorResult]:
        pending, self._pending = self._pending, []
        return [self.actors[i].run(**req) for i, req in pending]

    def close(self) -> None:
        self._pending = []


class ProcessActors:
    """One local process per actor (a :class:`leader.workers.WorkerPool` of :class:`PlannerActor`)."""

    def __init__(self, spec: ActorSpec, num_actors: int, episodes_done: list[int]):
        self.pool = workers_mod.WorkerPool(num_actors, PlannerActor,
                                           lambda i: (spec, i, episodes_done[i]), name="leader-actor")

    def submit(self, actor: int, **request) -> None:
        self.pool.submit(actor, request)

    def poll(self, timeout: float | None = None) -> list[ActorResult]:
        try:
            answers = self.pool.answers(timeout)
        except workers_mod.WorkerError as exc:
            raise ActorError(str(exc).replace("worker processes", "actor processes")) from None
        for a in answers:
            if isinstance(a.result, workers_mod.Failed):
                raise ActorError(f"actor {a.worker} failed:\n{a.result.traceback}")
        return [a.result for a in answers]

    def close(self) -> None:
        self.pool.close()


class RayActors:
    """The actors as Ray actors, one CPU each, on the cluster at ``address`` (or a running local one)."""

    def __init__(self, spec: ActorSpec, num_actors: int, episodes_done: list[int], address: str | None = None):
        try:
            import ray
        except ImportError:
            raise ImportError("the Ray backend needs the optional extra: pip install -e '.[ray]'") from None
        self.ray = ray
        if not ray.is_initialized():
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        remote = ray.remote(num_cpus=1)(PlannerActor)
        self.actors = [remote.remote(spec, i, episodes_done[i]) for i in range(num_actors)]
        self._futures: dict = {}

    def submit(self, actor: int, **request) -> None:
        weights = request.get("weights")
        if weights is not None:
            request = {**request, "weights": self.ray.put(weights)}
        self._futures[self.actors[actor].run.remote(**request)] = actor

    def poll(self, timeout: float | None = None) -> list[ActorResult]:
        if not self._futures:
            return []
        refs = list(self._futures)
        ready, _ = self.ray.wait(refs, num_returns=1, timeout=timeout)
        if ready:
            ready, _ = self.ray.wait(refs, num_returns=len(refs), timeout=0)
        out = []
        for ref in ready:
            actor = self._futures.pop(ref)
            try:
                out.append(self.ray.get(ref))
            except Exception as exc:  # a RayTaskError wraps the actor's traceback
                raise ActorError(f"actor {actor} failed: {exc}") from None
        return out

    def close(self) -> None:
        for a in self.actors:
            self.ray.kill(a)
        self._futures = {}


def make_actors(backend: str, spec: ActorSpec, num_actors: int, episodes_done: list[int],
                ray_address: str | None = None):
    """The actor backend by name: ``inprocess``, ``process`` or ``ray``."""
    if backend == "inprocess":
        return InProcessActors(spec, num_actors, episodes_done)
    if backend == "process":
        return ProcessActors(spec, num_actors, episodes_done)
    if backend == "ray":
        return RayActors(spec, num_actors, episodes_done, ray_address)
    raise ValueError(f"unknown actor backend {backend!r}: choose inprocess, process or ray")
