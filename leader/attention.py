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

People choose a planner as two names: the attention over intentions
(``--planner uniform|ttc|belief|leader``, and ``oracle`` in the evaluation)
and the proposal over behaviours (``--behaviours none|belief|...``, by default
the planner's own, :data:`DEFAULT_BEHAVIOURS`). :func:`resolve` turns the
pair into the registry's name (``belief`` and ``belief`` give
``belief_beh``), which is the key of run logs and tables.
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

NO_BEHAVIOURS = "none"
BEHAVIOUR_NAMES = (NO_BEHAVIOURS, "belief", "uniform", "ttc", "critical", "truth")
"""What ``--behaviours`` may name, in the order help texts list them: none, a proposal of
:data:`BEHAVIOUR_PROPOSALS`, or ``truth`` (Oracle+, evaluation only)."""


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
        attention: the short name of its attention over intentions, what ``--planner`` takes
            (``ttc`` for ``ttc_beh``); empty: the planner's own name.
        behaviours: its proposal over behaviours, what ``--behaviours`` takes: ``none`` (no
            behaviour hypotheses: the planner's agents all yield), a proposal of
            :data:`BEHAVIOUR_PROPOSALS`, or ``truth`` (the ceiling told who yields).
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
    attention: str = ""
    behaviours: str = "none"

    def __post_init__(self):
        if not self.attention:
            object.__setattr__(self, "attention", self.name)
        if self.behaviours not in BEHAVIOUR_NAMES:
            raise ValueError(f"planner {self.name!r}: behaviours must be one of {', '.join(BEHAVIOUR_NAMES)}, "
                             f"not {self.behaviours!r}")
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
    PlannerSpec("belief", "DESPOT-Belief (q = b)", "leader.attention:_belief"),
    PlannerSpec("leader", "LEADER", "leader.learning.shipped:load_learned_attention", learned=True),
    # The behaviour proposals that measured no better than their bases (docs/findings.md, "Behaviour
    # hypotheses") stay for the evaluation and leader drive, out of the view.
    PlannerSpec("uniform_beh", "DESPOT-Uniform + behaviours", "leader.attention:_uniform_beh", in_view=False,
                base="uniform", attention="uniform", behaviours="uniform"),
    PlannerSpec("ttc_beh", "DESPOT-TTC + behaviours", "leader.attention:_ttc_beh", in_view=False,
                base="ttc", attention="ttc", behaviours="ttc"),
    PlannerSpec("belief_beh", "DESPOT-Belief + behaviours (q = b)", "leader.attention:_belief_beh", base="belief",
                attention="belief", behaviours="belief"),
    PlannerSpec("critical_beh", "DESPOT-Belief + behaviours, the most critical agent oversampled",
                "leader.attention:_critical_beh", in_view=False, base="belief_beh", attention="belief",
                behaviours="critical"),
    PlannerSpec("leader_beh", "LEADER + behaviours (q = b over them)",
                "leader.learning.shipped:load_learned_attention_with_behaviours", learned=True, base="leader",
                attention="leader", behaviours="belief"),
    PlannerSpec("oracle", "Oracle (true intentions: a ceiling)", "leader.evaluation.oracle:OracleAttention",
                evaluation_only=True, in_view=False, episode="leader.evaluation.oracle:OracleEpisode"),
    PlannerSpec("oracle_yield", "Oracle+ (true intentions and yielding: a ceiling)",
                "leader.evaluation.oracle:YieldingOracleAttention", evaluation_only=True, in_view=False,
                episode="leader.evaluation.oracle:YieldingOracleEpisode", attention="oracle", behaviours="truth"),
    PlannerSpec("esac", "ESAC (RL)", "leader.rl.policy:load_esac", in_view=False, policy=True),
    PlannerSpec("smbpo", "SMBPO (RL)", "leader.rl.policy:load_smbpo", in_view=False, policy=True),
    PlannerSpec("sac", "SAC (RL, the ablation)", "leader.rl.policy:load_sac", in_view=False,
                policy=True),
)
"""Every planner, in the order that choices and tables list them."""


def _offered(spec: PlannerSpec, evaluation: bool) -> bool:
    return evaluation or not (spec.evaluation_only or spec.policy)


def planner_names(evaluation: bool = False) -> tuple[str, ...]:
    """The names of :data:`PLANNERS` (the run-log keys, ``belief_beh``), in order; the evaluation-only ones and
    the policies only with ``evaluation``. People name a planner by its two choices instead: :func:`resolve`."""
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


# ---------------------------------------------------------------------- one name per planner
DEFAULT_PLANNER = "belief"
"""The planner that ``leader drive``, ``leader viz`` and :mod:`leader.api` drive when none is named,
with its own behaviours (:data:`DEFAULT_BEHAVIOURS`): q = b over intentions and behaviours
(``belief_beh``), the best planner of every table measured so far (docs/findings.md). A learned
planner becomes the default only once its checkpoint was trained on today's simulator and measures at
least as well; the shipped LEADER checkpoint was trained on an earlier one."""

DEFAULT_BEHAVIOURS = {"uniform": NO_BEHAVIOURS, "ttc": NO_BEHAVIOURS, "belief": "belief", "leader": "belief"}
"""Each planner's behaviour proposal where none is asked for; a planner not listed (``oracle``) has none.

It follows the measurements (docs/findings.md, "Behaviour hypotheses" and the protocol's re-runs):
q = b with behaviours (``belief_beh``) beat q = b (``belief``) on every table, while the proposals
added to DESPOT-Uniform and DESPOT-TTC (``uniform_beh``, ``ttc_beh``) and the critical agent's
(``critical_beh``) measured no better than their bases. LEADER's generator has no output for the
behaviours; with ``belief`` it leaves them to the behaviour belief, as q = b does (``leader_beh``)."""

BEHAVIOUR_HELP = {
    NO_BEHAVIOURS: "no behaviour hypotheses: every agent yields to the ego",
    "belief": "the behaviour belief, q = b over behaviours",
    "uniform": "each behaviour 1/3",
    "ttc": "uniform for the agents within DESPOT-TTC's horizon",
    "critical": "uniform for the agent of the shortest time to collision",
    "truth": "told who attends to the ego and yields: Oracle+",
}
"""What each name of :data:`BEHAVIOUR_NAMES` proposes, for help texts."""


def default_behaviours(planner_name: str) -> str:
    """The behaviours of ``planner_name`` (a short name, ``belief``) where none are asked for."""
    return DEFAULT_BEHAVIOURS.get(planner_name, NO_BEHAVIOURS)


def _pairs(evaluation: bool, view: bool) -> list[PlannerSpec]:
    """The attentions a context offers: the view's, a command's, or (``evaluation``) all of them."""
    return [p for p in PLANNERS if not p.policy and _offered(p, evaluation) and (p.in_view or not view)]


def attention_names(evaluation: bool = False, view: bool = False) -> tuple[str, ...]:
    """What ``--planner`` takes: the attentions over intentions (``uniform``, ``ttc``, ``belief``, ``leader``;
    ``oracle`` with ``evaluation``), in the registry's order."""
    return tuple(dict.fromkeys(p.attention for p in _pairs(evaluation, view)))


def behaviour_names(evaluation: bool = False, view: bool = False) -> tuple[str, ...]:
    """What ``--behaviours`` takes: the names of :data:`BEHAVIOUR_NAMES` that some planner of the context uses
    (``view``: the browser view's; ``evaluation``: ``leader eval``'s, the ceiling's ``truth`` too)."""
    used = {p.behaviours for p in _pairs(evaluation, view)}
    return tuple(b for b in BEHAVIOUR_NAMES if b in used)


def behaviours_of(planner_name: str, evaluation: bool = False, view: bool = False) -> tuple[str, ...]:
    """The behaviours that ``planner_name`` (a short name) comes with in the context, in help order."""
    used = {p.behaviours for p in _pairs(evaluation, view) if p.attention == planner_name}
    return tuple(b for b in BEHAVIOUR_NAMES if b in used)


def resolve(planner_name: str, behaviours: str | None = None, *, evaluation: bool = False,
            view: bool = False) -> str:
    """The registry name (the run-log key) of a planner given as its two choices.

    Args:
        planner_name: the attention over intentions, one of :func:`attention_names` (``belief``).
        behaviours: the proposal over behaviours, one of :func:`behaviour_names` (``none``, ``belief``, ...);
            None: the planner's own (:func:`default_behaviours`).
        evaluation: the caller is ``leader eval``, which alone runs the ceilings (``oracle``, and its
            behaviours ``truth``).
        view: only the pairs that the browser view offers (:attr:`PlannerSpec.in_view`).

    Returns:
        The name in :data:`PLANNERS`: ``belief_beh`` for (``belief``, ``belief``), ``ttc`` for
        (``ttc``, ``none``), ``oracle_yield`` for (``oracle``, ``truth``).

    Raises:
        ValueError: an unknown planner or behaviours name, or a pair that is no planner here; the message
            names the valid ones.
    """
    names = attention_names(evaluation, view)
    if planner_name not in names:
        raise ValueError(_unknown_planner(planner_name, names, evaluation))
    if behaviours is None:
        behaviours = default_behaviours(planner_name)
    valid = behaviour_names(evaluation)
    if behaviours not in valid:
        raise ValueError(f"unknown behaviours {behaviours!r}: choose from {', '.join(valid)}")
    for p in _pairs(evaluation, view):
        if (p.attention, p.behaviours) == (planner_name, behaviours):
            return p.name
    options = _either(behaviours_of(planner_name, evaluation, view))
    outside = [p for p in _pairs(evaluation, False) if (p.attention, p.behaviours) == (planner_name, behaviours)]
    if view and outside:
        raise ValueError(f"planner {planner_name!r} with behaviours {behaviours!r} ({outside[0].label}) is not "
                         f"offered in the view (leader drive and leader eval run it); in the view {planner_name} "
                         f"takes behaviours {options}")
    raise ValueError(f"planner {planner_name!r} has no behaviours {behaviours!r}: with {planner_name} choose "
                     f"behaviours {options}")


def _either(items, word: str = "or") -> str:
    """``a``, ``a or b``, ``a, b or c`` (or with another ``word``)."""
    items = list(items)
    return items[0] if len(items) == 1 else f"{', '.join(items[:-1])} {word} {items[-1]}"


def _unknown_planner(name: str, names: tuple[str, ...], evaluation: bool) -> str:
    known = {p.name: p for p in PLANNERS}
    spec = known.get(name)
    if spec is not None and spec.policy:
        return (f"planner {name!r} ({spec.label}) is a driving policy, not an attention: only leader eval runs it "
                f"(--planners ...,{name})")
    if spec is not None and spec.evaluation_only and not evaluation:
        return f"planner {name!r} ({spec.label}) is for evaluation only: run it with leader eval"
    if spec is not None and spec.attention != name:
        return (f"{name!r} is the run-log name of planner {spec.attention!r} with behaviours "
                f"{spec.behaviours!r}: give those two (planner {spec.attention}, behaviours {spec.behaviours})")
    return f"unknown planner {name!r}: choose from {', '.join(names)}"


def attention_help(evaluation: bool = False, view: bool = False) -> str:
    """``name (label), ...`` of :func:`attention_names`, for help texts."""
    return ", ".join(f"{n} ({planner(n).label})" for n in attention_names(evaluation, view))


def behaviours_help(evaluation: bool = False, view: bool = False, defaults: bool = True) -> str:
    """What each behaviours name proposes, which planner takes which, and (``defaults``) each planner's own,
    for help texts (``view``: the pairs the browser view offers)."""
    planners = attention_names(evaluation, view)
    what = ", ".join(f"{b} ({BEHAVIOUR_HELP[b]})" for b in behaviour_names(evaluation, view))
    pairs = "; ".join(f"{p} takes {_either(behaviours_of(p, evaluation, view))}" for p in planners)
    by_default: dict[str, list[str]] = {}
    for p in planners:
        by_default.setdefault(default_behaviours(p), []).append(p)
    own = ", ".join(f"{b} for {_either(ps, 'and')}" for b, ps in by_default.items())
    where = "in the view " if view else ""
    text = f"{what}; {where}{pairs}"
    return f"{text} (default: the planner's own, following the measurements: {own})" if defaults else text


def _check_pairs() -> None:
    seen = {}
    for p in PLANNERS:
        if not p.policy and (p.attention, p.behaviours) in seen:
            raise ValueError(f"planners {seen[p.attention, p.behaviours]!r} and {p.name!r} are both "
                             f"{p.attention!r} with behaviours {p.behaviours!r}")
        seen[p.attention, p.behaviours] = p.name
    for name, behaviours in DEFAULT_BEHAVIOURS.items():
        if (name, behaviours) not in seen:
            raise ValueError(f"the default behaviours of {name!r}, {behaviours!r}, are no planner")


_check_pairs()


def make_attention(name: str, seed: int = 0, checkpoint=None, evaluation: bool = False) -> Attention:
    """The attention of the planner called ``name`` (see :data:`PLANNERS`).

    Args:
        name: a name of :data:`PLANNERS` (``ttc``, ``belief_beh``; ``oracle`` with ``evaluation``), as
            :func:`resolve` gives it for a planner and its behaviours.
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
