"""Attention: the importance distribution q over each exo-agent's intentions.

One interface, ``q = attention(b, z)``: given the belief ``b`` (N, M) and the
observation ``z`` (a :class:`leader.observation.DrivingObs`), return ``q``
(N, M), zero on invalid intentions and summing to one over each agent's valid
ones. The IS-DESPOT planner samples start states from ``q`` and corrects with
``p / q`` weights.

- :class:`UniformAttention` (DESPOT-Uniform): q uniform over valid intentions.
- :class:`TTCAttention` (DESPOT-TTC): q proportional to 1 / t_c, t_c the time
  to collision with the ego if the agent keeps its speed on that path and the
  ego keeps its own on its reference path; floored so no intention gets zero.
- :class:`BeliefAttention`: q = b, plain DESPOT sampling from the belief.
- The learned generator (``leader.learning``) implements the same interface.

An attention may also attend over each agent's behaviour towards the ego
(yields, does not see it, does not yield; the model's ``BEHAVIOURS``): it then
has ``behaviour_q(b_beh, z)``, (N, 3) from the behaviour belief (N, 3), and the
planner samples the pair (intention, behaviour). :class:`BehaviourAttention`
adds it to any attention: uniform over the three, the behaviour belief
itself, (``ttc``) uniform for the agents that may meet the ego within the
TTC horizon and the belief for the rest, or (``critical``) uniform for the
one agent of the shortest time to collision only. Without it the planner's
agents all yield.

The planners by name: :data:`PLANNERS` is the one registry of the attentions
that the command line, the evaluation, the tables and the browser view offer
(their names, labels and constructors); :func:`make_attention` makes one.
The registry also names the RL baselines (ESAC, SMBPO): policies that drive
instead of attending, which only the evaluation runs (``policy`` entries).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np


class Attention(Protocol):
    """What every attention implements."""

    name: str

    def reset(self) -> None:
        """Forget what was carried between the steps of an episode."""

    def __call__(self, belief: np.ndarray, obs) -> np.ndarray:
        """(N, M) importance distribution from the belief (N, M) and the observation."""


def normalise(weights: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Rows of ``weights`` normalised over the ``valid`` entries; empty rows stay zero."""
    w = np.where(valid, np.maximum(weights, 0.0), 0.0)
    total = w.sum(axis=-1, keepdims=True)
    return np.where(total > 0.0, w / np.where(total > 0.0, total, 1.0), 0.0)


class UniformAttention:
    """DESPOT-Uniform: every valid intention equally likely."""

    name = "uniform"

    def reset(self) -> None:
        pass

    def __call__(self, belief: np.ndarray, obs) -> np.ndarray:
        valid = obs.path_valid & obs.exo_valid[:, None]
        return normalise(valid.astype(np.float64), valid)


class BeliefAttention:
    """Sampling from the belief itself (q = b)."""

    name = "belief"

    def reset(self) -> None:
        pass

    def __call__(self, belief: np.ndarray, obs) -> np.ndarray:
        valid = obs.path_valid & obs.exo_valid[:, None]
        return normalise(np.asarray(belief, dtype=np.float64), valid)


def positions_along(points: np.ndarray, lengths: np.ndarray, s0: np.ndarray, speed: np.ndarray,
                    times: np.ndarray) -> np.ndarray:
    """Positions of agents moving at constant speed along polylines.

    Args:
        points: (..., P, 2) path vertices [m] (a path of fewer vertices repeats its last one).
        lengths: (...,) number of vertices in use per path.
        s0: (...,) arc length the agent is at now [m].
        speed: (...,) speed [m/s].
        times: (T,) times ahead [s].

    Returns:
        (..., T, 2) positions; an agent stops at the end of its path.
    """
    seg = np.hypot(*np.moveaxis(np.diff(points, axis=-2), -1, 0))
    p = points.shape[-2]
    in_use = np.arange(p - 1) < (np.asarray(lengths)[..., None] - 1)
    seg = np.where(in_use, seg, 0.0)
    arc = np.concatenate([np.zeros(seg.shape[:-1] + (1,)), np.cumsum(seg, axis=-1)], axis=-1)  # (..., P)
    s = np.asarray(s0)[..., None] + np.asarray(speed)[..., None] * times  # (..., T)
    s = np.minimum(s, arc[..., -1:])
    flat_arc = arc.reshape(-1, p)
    flat_pts = points.reshape(-1, p, 2)
    flat_s = s.reshape(-1, len(times))
    out = np.empty(flat_s.shape + (2,))
    for k in range(len(flat_arc)):
        a = flat_arc[k]
        # strictly increasing arc for np.interp: drop repeated tail vertices
        n_use = max(int(np.searchsorted(a, a[-1], side="left")) + 1, 1)
        if n_use < 2:
            out[k] = flat_pts[k, 0]
            continue
        out[k, :, 0] = np.interp(flat_s[k], a[:n_use], flat_pts[k, :n_use, 0])
        out[k, :, 1] = np.interp(flat_s[k], a[:n_use], flat_pts[k, :n_use, 1])
    return out.reshape(s.shape + (2,))


def time_to_collision(ego_future: np.ndarray, exo_future: np.ndarray, clearance: np.ndarray,
                      times: np.ndarray) -> np.ndarray:
    """First time the ego and an agent come closer than their clearance.

    Args:
        ego_future: (T, 2) ego positions at ``times`` [m].
        exo_future: (..., T, 2) agent positions at ``times`` [m].
        clearance: (...,) or scalar, centre distance that counts as a collision [m].
        times: (T,) [s].

    Returns:
        (...,) time to collision [s], ``inf`` where none happens within ``times``.
    """
    d = np.hypot(*np.moveaxis(exo_future - ego_future, -1, 0))  # (..., T)
    hit = d < np.asarray(clearance)[..., None]
    first = np.argmax(hit, axis=-1)
    return np.where(hit.any(axis=-1), times[first], np.inf)


@dataclass(frozen=True)
class TTCConfig:
    """DESPOT-TTC's criticality score.

    Attributes:
        horizon: how far ahead collisions are looked for [s].
        dt: time step of the look-ahead [s].
        min_ttc: t_c below this counts as this (keeps 1/t_c finite) [s].
        max_ttc: an intention that never meets the ego within the horizon
            counts as meeting it after this long; this floors the weights [s].
        clearance_scale: centre distance that counts as a collision, as a
            multiple of the sum of the two bodies' half diagonals (unitless).
    """

    horizon: float = 6.0
    dt: float = 1.0 / 3.0
    min_ttc: float = 0.1
    max_ttc: float = 30.0
    clearance_scale: float = 1.0

    def __post_init__(self):
        if not (self.horizon > 0 and self.dt > 0 and self.min_ttc > 0):
            raise ValueError("horizon, dt and min_ttc must be positive")
        if not self.max_ttc >= self.horizon:
            raise ValueError("max_ttc must be at least the horizon")


class TTCAttention:
    """DESPOT-TTC: attention proportional to the inverse time to collision."""

    name = "ttc"

    def __init__(self, config: TTCConfig | None = None):
        self.config = config or TTCConfig()

    def reset(self) -> None:
        pass

    def scores(self, obs) -> np.ndarray:
        """(N, M) unnormalised weights 1 / clip(t_c, min_ttc, max_ttc) [1/s]."""
        c = self.config
        times = np.arange(1, int(round(c.horizon / c.dt)) + 1) * c.dt
        ego_future = positions_along(obs.ego_path[None], np.array([len(obs.ego_path)]),
                                     np.array([obs.ego_s]), np.array([obs.ego_speed]), times)[0]
        n, m = obs.path_valid.shape
        speed = np.broadcast_to(obs.exo_speed[:, None], (n, m))
        exo_future = positions_along(obs.paths, obs.path_num_points, obs.path_s, speed, times)
        half_diag = 0.5 * np.hypot(obs.exo_length, obs.exo_width)
        ego_half = 0.5 * float(np.hypot(obs.ego_length, obs.ego_width))
        clearance = c.clearance_scale * (half_diag[:, None] + ego_half)
        ttc = time_to_collision(ego_future, exo_future, np.broadcast_to(clearance, (n, m)), times)
        return 1.0 / np.clip(ttc, c.min_ttc, c.max_ttc)

    def __call__(self, belief: np.ndarray, obs) -> np.ndarray:
        valid = obs.path_valid & obs.exo_valid[:, None]
        return normalise(self.scores(obs), valid)


BEHAVIOUR_PROPOSALS = ("uniform", "belief", "ttc", "critical")
"""How :class:`BehaviourAttention` draws the behaviours (see the module)."""


class BehaviourAttention:
    """An attention over intentions, plus a proposal over each agent's behaviour towards the ego.

    Args:
        base: the attention over intentions (its ``q`` is this one's).
        proposal: ``uniform`` (each behaviour 1/3), ``belief`` (the behaviour belief), ``ttc``
            (uniform for each agent with a finite time to collision on some valid intention within
            :class:`TTCConfig`'s horizon, the belief for the others) or ``critical`` (uniform for the
            one agent of the shortest such time, the belief for all others: the weights of K
            scenarios are products over the agents, so oversampling many agents at once leaves
            few scenarios that count).
        name: the planner's name.
    """

    def __init__(self, base, proposal: str, name: str):
        if proposal not in BEHAVIOUR_PROPOSALS:
            raise ValueError(f"behaviour proposal must be one of {', '.join(BEHAVIOUR_PROPOSALS)}, not {proposal!r}")
        self.base, self.proposal, self.name = base, proposal, name
        self._ttc = TTCAttention() if proposal in ("ttc", "critical") else None

    def reset(self) -> None:
        self.base.reset()

    def __call__(self, belief: np.ndarray, obs) -> np.ndarray:
        return self.base(belief, obs)

    def behaviour_q(self, behaviour_belief: np.ndarray, obs) -> np.ndarray:
        """(N, B) proposal over each agent's behaviours from the behaviour belief (N, B); empty slots zero."""
        b = np.asarray(behaviour_belief, dtype=np.float64)
        valid = np.broadcast_to(obs.exo_valid[:, None], b.shape)
        uniform = np.ones_like(b)
        if self.proposal == "uniform":
            return normalise(uniform, valid)
        if self.proposal == "belief":
            return normalise(b, valid)
        floor = 1.0 / self._ttc.config.max_ttc
        score = np.where(obs.path_valid & obs.exo_valid[:, None], self._ttc.scores(obs), 0.0).max(axis=1)
        near = score > floor
        if self.proposal == "critical" and near.any():
            near = np.arange(len(score)) == int(np.argmax(score))
        return normalise(np.where(near[:, None], uniform, b), valid)


# ---------------------------------------------------------------------- the planners by name
def _uniform(seed: int = 0, checkpoint=None) -> UniformAttention:
    return UniformAttention()


def _ttc(seed: int = 0, checkpoint=None) -> TTCAttention:
    return TTCAttention()


def _belief(seed: int = 0, checkpoint=None) -> BeliefAttention:
    return BeliefAttention()


def _uniform_beh(seed: int = 0, checkpoint=None) -> BehaviourAttention:
    return BehaviourAttention(UniformAttention(), "uniform", "uniform_beh")


def _ttc_beh(seed: int = 0, checkpoint=None) -> BehaviourAttention:
    return BehaviourAttention(TTCAttention(), "ttc", "ttc_beh")


def _belief_beh(seed: int = 0, checkpoint=None) -> BehaviourAttention:
    return BehaviourAttention(BeliefAttention(), "belief", "belief_beh")


def _critical_beh(seed: int = 0, checkpoint=None) -> BehaviourAttention:
    return BehaviourAttention(BeliefAttention(), "critical", "critical_beh")


@dataclass(frozen=True)
class PlannerSpec:
    """One planner (an attention for IS-DESPOT) that the commands, the evaluation and the view offer.

    The constructor is named by an entry point string, ``"module:attribute"``,
    imported only when a planner is made. The learned attention lives in
    :mod:`leader.learning`, a layer above this module (learning drives the
    closed loop, which plans with attentions): importing it here would run a
    dependency upward, close an import cycle, and make every user of the
    hand-written attentions import torch. Resolving the string at
    :func:`make_attention` time keeps the registry in one place all the same.

    Attributes:
        name: the planner's key on the command line, in run logs and tables (``ttc``).
        label: its name for people, in tables and the browser view (``DESPOT-TTC``).
        entry_point: ``"module:attribute"`` of a callable ``(seed=, checkpoint=) -> Attention``;
            ``seed`` seeds any randomness of the attention, ``checkpoint`` is a file or run
            folder of learned weights (None: the shipped ones); attentions without either ignore them.
        evaluation_only: an attention that may be evaluated but never trained with or against
            (say, one that reads the true intentions); :func:`make_attention` builds it only when
            asked with ``evaluation=True``, and the commands other than ``leader eval`` and the
            view do not offer it.
        in_view: offered by the browser view.
        episode: ``"module:attribute"`` of the closed-loop episode class the planner needs, where
            it is not the plain :class:`leader.driving.loop.Episode` (the true-intention ceiling
            replaces the belief, so it needs its own); None: the plain one.
        base: the planner this one extends with behaviour hypotheses (``uniform`` for
            ``uniform_beh``): the tables pair the two run by run; None: none.
        learned: its attention loads learned weights (``checkpoint``), which the evaluation names by
            their digest in each run's line.
        policy: not an attention but a driving policy (an RL baseline): the entry point makes a
            policy of a trained checkpoint (``checkpoint`` required) that acts on the Gymnasium
            environment's observation. :func:`make_attention` never builds one, the names and
            help of the commands other than ``leader eval`` leave it out, and the view does not
            offer it; the evaluation drives it on the same worlds (``leader.evaluation.protocol``).
    """

    name: str
    label: str
    entry_point: str
    evaluation_only: bool = False
    in_view: bool = True
    episode: str | None = None
    base: str | None = None
    learned: bool = False
    policy: bool = False

    def __post_init__(self):
        for field, point in (("entry_point", self.entry_point), ("episode", self.episode)):
            if point is None:
                continue
            module, sep, attribute = point.partition(":")
            if not (module and sep and attribute):
                raise ValueError(f"planner {self.name!r}: {field} must be 'module:attribute', not {point!r}")
        if self.in_view and (self.evaluation_only or self.policy):
            raise ValueError(f"planner {self.name!r}: an evaluation-only planner is not offered by the view")

    def constructor(self) -> Callable:
        """The callable behind :attr:`entry_point` (imports its module)."""
        return _resolve(self.entry_point)

    def episode_class(self):
        """The episode class behind :attr:`episode`, or None for the plain closed loop."""
        return None if self.episode is None else _resolve(self.episode)


def _resolve(point: str):
    module, _, attribute = point.partition(":")
    target = importlib.import_module(module)
    for part in attribute.split("."):
        target = getattr(target, part)
    return target


PLANNERS: tuple[PlannerSpec, ...] = (
    PlannerSpec("uniform", "DESPOT-Uniform", "leader.attention:_uniform"),
    PlannerSpec("ttc", "DESPOT-TTC", "leader.attention:_ttc"),
    PlannerSpec("belief", "DESPOT-Belief (q = b)", "leader.attention:_belief", in_view=False),
    PlannerSpec("leader", "LEADER", "leader.learning.shipped:load_learned_attention", learned=True),
    PlannerSpec("uniform_beh", "DESPOT-Uniform + behaviours", "leader.attention:_uniform_beh", in_view=False,
                base="uniform"),
    PlannerSpec("ttc_beh", "DESPOT-TTC + behaviours", "leader.attention:_ttc_beh", in_view=False,
                base="ttc"),
    PlannerSpec("belief_beh", "DESPOT-Belief + behaviours (q = b)", "leader.attention:_belief_beh", base="belief"),
    PlannerSpec("critical_beh", "DESPOT-Belief + behaviours, the most critical agent oversampled",
                "leader.attention:_critical_beh", in_view=False, base="belief_beh"),
    PlannerSpec("leader_beh", "LEADER + behaviours (q = b over them)",
                "leader.learning.shipped:load_learned_attention_with_behaviours", learned=True, base="leader"),
    PlannerSpec("oracle", "Oracle (true intentions: a ceiling)", "leader.evaluation.oracle:OracleAttention",
                evaluation_only=True, in_view=False, episode="leader.evaluation.oracle:OracleEpisode"),
    PlannerSpec("oracle_yield", "Oracle+ (true intentions and yielding: a ceiling)",
                "leader.evaluation.oracle:YieldingOracleAttention", evaluation_only=True, in_view=False,
                episode="leader.evaluation.oracle:YieldingOracleEpisode"),
    PlannerSpec("esac", "ESAC (RL)", "leader.rl.policy:load_esac", in_view=False, policy=True),
    PlannerSpec("smbpo", "SMBPO (RL)", "leader.rl.policy:load_smbpo", in_view=False, policy=True),
)
"""Every planner, in the order that choices and tables list them."""


def _offered(spec: PlannerSpec, evaluation: bool) -> bool:
    return evaluation or not (spec.evaluation_only or spec.policy)


def planner_names(evaluation: bool = False) -> tuple[str, ...]:
    """The names of :data:`PLANNERS`, in order; the evaluation-only ones and the policies only with ``evaluation``."""
    return tuple(p.name for p in PLANNERS if _offered(p, evaluation))


def planner(name: str) -> PlannerSpec:
    """The entry of :data:`PLANNERS` called ``name``.

    Raises:
        ValueError: no planner has that name.
    """
    for p in PLANNERS:
        if p.name == name:
            return p
    raise ValueError(f"unknown planner {name!r}: choose from {', '.join(planner_names())}")


def planner_help(evaluation: bool = False) -> str:
    """``name (label), ...`` for help texts (the evaluation-only planners only with ``evaluation``)."""
    return ", ".join(f"{p.name} ({p.label})" for p in PLANNERS if _offered(p, evaluation))


def make_attention(name: str, seed: int = 0, checkpoint=None, evaluation: bool = False) -> Attention:
    """The attention of the planner called ``name`` (see :data:`PLANNERS`).

    Args:
        name: a planner name (``uniform``, ``ttc``, ``belief``, ``leader``; ``oracle`` with ``evaluation``).
        seed: seed of the attention's own randomness (the learned generator's noise).
        checkpoint: learned weights, a file or a run folder (None: the shipped ones).
        evaluation: the caller is the evaluation (:mod:`leader.evaluation`), which alone may build an
            evaluation-only planner.

    Raises:
        ValueError: no planner has that name, it is evaluation-only and ``evaluation`` is not set, or it
            is a driving policy (an RL baseline), not an attention.
        leader.learning.checkpoint.CheckpointError: a learned attention's weights do not load.
    """
    spec = planner(name)
    if spec.policy:
        raise ValueError(f"planner {name!r} ({spec.label}) is a driving policy, not an attention: IS-DESPOT cannot "
                         f"plan with it; evaluate it with leader eval --planners ...,{name} --rl-checkpoint "
                         f"{name}=RUN/last.pt")
    if spec.evaluation_only and not evaluation:
        raise ValueError(f"planner {name!r} ({spec.label}) is for evaluation only: run it with leader eval")
    return spec.constructor()(seed=seed, checkpoint=checkpoint)
