"""The driving planner: IS-DESPOT on the driving model, from (b, q, z) to an acceleration.

At each decision the K scenarios' start states are the observed ego and
agents with one intention per agent sampled from the attention q; each
scenario weighs prod_i b_i(theta_i) / q_i(theta_i), normalised (IS-DESPOT).

Where the attention also attends over the agents' behaviours towards the ego
(:data:`leader.driving.model.BEHAVIOURS`: yields, does not see the ego, does
not yield), each agent's hidden variable is the pair (intention, behaviour):
its belief is b_i(theta) times the behaviour belief (which starts at the
crowd's rates, :func:`behaviour_prior`), its proposal q_i(theta) times the
attention's behaviour proposal, and the weights take both ratios. Without it
every scenario's agents yield as the model's inputs say.
"""

from __future__ import annotations

import numpy as np

from leader.despot import importance
from leader.despot.config import PlannerConfig
from leader.despot.model import Model
from leader.despot.search import Planner, SearchResult
from leader.driving import model as dm
from leader.driving import reward
from leader.observation import DrivingObs
from sim2d import layout

# The reference LEADER planner: 5 scenarios, depth 12, discount 0.95, 20-step
# rollouts, 0.3 s per decision at 3 Hz.
LEADER_PLANNER = PlannerConfig(num_scenarios=5, depth=12, rollout_depth=20, discount=0.95, xi=0.95,
                               regularization=0.0, time_per_move=0.3, max_trials=None,
                               belief_capacity=1 << 12)


# Share of uniform mixed into q before sampling, so that q > 0 wherever b > 0.
Q_FLOOR = 1e-3
FRONT_MARGIN = 1.0
"""The planner's safety margin ahead [m]: its model counts a gap ahead of the ego under this as a
collision, so that it does not tailgate. Without it every planner, the ceiling included, followed
slower agents at 0.1-0.3 m and struck them when their speed wavered, its speed moving in steps of
1 m/s (``tests/leader/test_driving.py`` drives the case)."""


def make_model(num_slots: int, num_intentions: int, path_points: int) -> Model:
    """The driving model with zero-filled data of the given sizes."""
    return Model(name="driving", num_actions=reward.NUM_ACTIONS, state_dim=dm.state_dim(num_slots), step=dm.step,
                 default_action=dm.default_action, upper_bound=dm.upper_bound, rollout=dm.rollout,
                 rollout_reuse=dm.rollout_reuse, data=dm.empty_data(num_slots, num_intentions, path_points, 8))


FIRST_RUN_NOTE = "compiling the planner's kernels (first run only, about a minute on two cores)"
"""What a cold start waits for, and roughly how long (measured: about 52 s on two cores)."""


def first_run_note() -> str | None:
    """:data:`FIRST_RUN_NOTE` where the driving search is not in numba's disk cache yet, else None.

    The generated search is named after the digest of every file the model
    imports (the simulator's kernels included), so a cached search means
    that those kernels were compiled from today's sources too.
    """
    from leader.despot import search

    return None if search.is_cached(make_model(1, 1, 2)) else FIRST_RUN_NOTE


class DrivingPlanner:
    """Plans the ego's acceleration in a :class:`sim2d.world.Simulator`'s world.

    Args:
        sim: the simulator whose motion model (bodies, GAMMA, noise) the
            planner's model shares.
        config: the search's settings (default: the reference LEADER planner).
        num_slots: exo-agent slots in the observation (N).
        noise: model the transition noise (off only for tests that compare
            the model with the simulator step by step).
        yield_cone_deg: agents yield to the ego only when it lies within this
            angle of their heading (see :mod:`leader.driving.model`); None:
            always, as in the simulator.
        light_rollouts: the search's default-policy rollouts step a crowd whose agents
            avoid the ego but not each other (:func:`leader.driving.model.rollout`); the
            tree's steps stay the full model.
        front_margin: the model's collision test reaches this far beyond the ego's front [m]
            (default :data:`FRONT_MARGIN`; 0 for tests that compare the model with the world).
    """

    def __init__(self, sim, config: PlannerConfig = LEADER_PLANNER, num_slots: int = 20, noise: bool = True,
                 yield_cone_deg: float | None = None, light_rollouts: bool = False,
                 front_margin: float | None = None):
        c = sim.config
        self.sim = sim
        self.config = config
        self.num_slots = num_slots
        self.noise = noise
        self.yield_cone_deg = yield_cone_deg
        self.light_rollouts = bool(light_rollouts)
        self.front_margin = FRONT_MARGIN if front_margin is None else float(front_margin)
        self.model = make_model(num_slots, c.max_candidates, c.path_points)
        self.planner = Planner(self.model, config)
        self._data = dm.empty_data(num_slots, c.max_candidates, c.path_points, 8)
        self.bind(sim)

    def bind(self, sim) -> None:
        """Take the motion model (bodies, GAMMA, noise, crowd speeds) of ``sim``.

        A simulator with other sizes (candidates, path points) needs its own planner.
        """
        c = sim.config
        if (c.max_candidates, c.path_points) != self._data.inputs.cand_points.shape[1:3]:
            raise ValueError("the simulator's candidate paths do not fit this planner")
        self.sim = sim
        self.behaviour_prior = behaviour_prior(sim.crowd)
        inputs = self._data.inputs._replace(types=np.array(sim.types), gp=np.array(sim.gp), resp=np.array(sim.resp),
                                            sp=np.array(sim.sp), ego_length=float(c.ego_length),
                                            ego_width=float(c.ego_width))
        self._data = self._data._replace(inputs=inputs)

    def model_data(self, obs: DrivingObs, yielding: tuple[np.ndarray, np.ndarray] | None = None) -> dm.Data:
        """The model's data for one decision (the planner's scratch buffers with the observation's inputs).

        ``yielding``: (sees_ego (N,) bool, ego_resp (N,)) of the observed agents, which the ego cannot
        observe; only the evaluation's ceiling passes it (the model otherwise assumes every agent
        attends to the ego and yields fully).
        """
        c = self.sim.config
        n = self.num_slots
        if obs.num_slots != n:
            raise ValueError(f"observation has {obs.num_slots} slots, the planner {n}")
        inputs = self._data.inputs._replace(
            route=np.ascontiguousarray(obs.ego_path, dtype=np.float64),
            cand_points=np.ascontiguousarray(obs.paths, dtype=np.float64),
            cand_n=np.where(obs.path_valid, obs.path_num_points, 0).astype(np.int64),
            kind=obs.exo_type.astype(np.int64),
            valid=(obs.exo_valid & obs.path_valid.any(axis=1)).astype(np.bool_),
            length=obs.exo_length.astype(np.float64),
            width=obs.exo_width.astype(np.float64),
            # The agents' preferred speeds are hidden: the model assumes each
            # keeps the speed it has (so a stopped car stays stopped).
            pref_speed=np.maximum(obs.exo_speed, 0.0).astype(np.float64),
            params=dm.model_params(len(obs.ego_path), c.ds, c.ego_v_max, noise=self.noise,
                                   yield_cone_deg=self.yield_cone_deg, discount=self.config.discount,
                                   nonyield_share=self.sim.crowd.nonyielding_share,
                                   light_rollouts=self.light_rollouts, front_margin=self.front_margin))
        if yielding is not None:
            sees, resp = yielding
            if np.shape(sees) != (n,) or np.shape(resp) != (n,):
                raise ValueError(f"yielding must be two ({n},) arrays, not {np.shape(sees)} and {np.shape(resp)}")
            inputs = inputs._replace(sees_ego=np.ascontiguousarray(sees, dtype=np.bool_),
                                     ego_resp=np.ascontiguousarray(resp, dtype=np.float64))
        return self._data._replace(inputs=inputs)

    def start_states(self, obs: DrivingObs, belief: np.ndarray, q: np.ndarray, rng: np.random.Generator,
                     behaviour: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """K start states with intentions drawn from q, and their weights p/q.

        ``behaviour``: (belief, proposal), each (N, NUM_BEHAVIOURS), over every agent's behaviour
        towards the ego; the pair (intention, behaviour) is then drawn from the product of the two
        proposals and weighed by the product of the two ratios. None: every agent's behaviour is
        ``YIELDS`` (the model's inputs), and the draws are those of the intentions alone.
        """
        k = self.config.num_scenarios
        n, m = obs.path_valid.shape
        valid = obs.exo_valid & obs.path_valid.any(axis=1)
        rows = np.zeros((k, dm.state_dim(n)))
        _set_ego(rows, obs)
        for i in range(n):
            b = dm.EXO_START + i * dm.EXO_DIM
            rows[:, b + dm.A_X], rows[:, b + dm.A_Y] = obs.exo_xy[i]
            rows[:, b + dm.A_H], rows[:, b + dm.A_V] = obs.exo_heading[i], obs.exo_speed[i]
        idx = np.flatnonzero(valid)
        if len(idx) == 0:
            return rows, np.full(k, 1.0 / k)
        mask = obs.path_valid[idx]
        p = _rows(belief[idx], mask)
        # A defensive mixture keeps q positive wherever b is, as the weights need.
        qq = _rows((1.0 - Q_FLOOR) * _rows(q[idx], mask) + Q_FLOOR * _rows(np.ones_like(p), mask), mask)
        if behaviour is None:
            values, weights = importance.sample_independent(p, k, rng, qq)
            kinds = np.zeros_like(values)
        else:
            pb, qb = (np.asarray(x, dtype=np.float64) for x in behaviour)
            if pb.shape != (n, dm.NUM_BEHAVIOURS) or qb.shape != (n, dm.NUM_BEHAVIOURS):
                raise ValueError(f"behaviour belief and proposal must be ({n}, {dm.NUM_BEHAVIOURS}), "
                                 f"not {pb.shape} and {qb.shape}")
            every = np.ones((len(idx), dm.NUM_BEHAVIOURS), np.bool_)
            pb = _rows(pb[idx], every)
            qb = _rows((1.0 - Q_FLOOR) * _rows(qb[idx], every) + Q_FLOOR / dm.NUM_BEHAVIOURS, every)
            # One variable per agent: (intention, behaviour) flattened intention-major.
            joint = importance.sample_independent(_outer(p, pb), k, rng, _outer(qq, qb))
            values, kinds = np.divmod(joint[0], dm.NUM_BEHAVIOURS)
            weights = joint[1]
        for j, i in enumerate(idx):
            b = dm.EXO_START + i * dm.EXO_DIM
            rows[:, b + dm.A_INTENT] = values[:, j]
            rows[:, b + dm.A_S] = obs.path_s[i, values[:, j]]
            rows[:, b + dm.A_BEHAVIOUR] = kinds[:, j]
        return rows, weights

    def plan(self, obs: DrivingObs, belief: np.ndarray, q: np.ndarray, rng: np.random.Generator,
             yielding: tuple[np.ndarray, np.ndarray] | None = None,
             behaviour: tuple[np.ndarray, np.ndarray] | None = None) -> SearchResult:
        """One decision: the action (ACC / CUR / DEC), V-hat and the search's statistics
        (``yielding``: see :meth:`model_data`; ``behaviour``: see :meth:`start_states`)."""
        if yielding is not None and behaviour is not None:
            raise ValueError("plan: give the agents' yielding (known) or a belief over their behaviour, not both")
        drawn = [self.start_states(obs, belief, q, rng, behaviour) for _ in range(self.config.searches)]
        if len(drawn) == 1:
            states, weights = drawn[0]
        else:  # each of the independent searches on start states of its own
            states, weights = np.stack([d[0] for d in drawn]), np.stack([d[1] for d in drawn])
        return self.planner.search(states, weights, rng, self.model_data(obs, yielding))

    def predict_behaviours(self, obs: DrivingObs, action: int, intent: np.ndarray) -> np.ndarray:
        """Each behaviour's one-step prediction of every agent's pose (for the behaviour belief).

        One noiseless step of the model per behaviour, every agent on intention ``intent`` (N,)
        (its likeliest, say) and on that behaviour (an agent's own behaviour changes only its own
        velocity's constraint towards the ego, so all agents are predicted at once).

        Returns:
            (N, NUM_BEHAVIOURS, 3) predicted x, y [m], heading [rad]; invalid slots copy the current pose.
        """
        n = obs.num_slots
        data = self._noiseless_data(obs)
        valid = obs.exo_valid & obs.path_valid.any(axis=1)
        theta = np.where(obs.path_valid[np.arange(n), intent], intent, np.argmax(obs.path_valid, axis=1))
        out = np.repeat(obs.exo_pose()[:, None, :], dm.NUM_BEHAVIOURS, axis=1)
        for k in range(dm.NUM_BEHAVIOURS):
            row = _observed_row(obs, theta, k)
            dm.step(row, int(action), 0.5, data)
            out[valid, k] = _poses(row, n)[valid]
        return out

    def predict(self, obs: DrivingObs, action: int) -> np.ndarray:
        """Each intention's one-step prediction of every agent's pose (for the belief).

        One noiseless step of the model per intention index, with every agent
        on that intention (an agent's chosen velocity depends on its own
        path only, so all agents are predicted at once).

        Returns:
            (N, M, 3) predicted x, y [m], heading [rad]; invalid entries copy the
            current pose.
        """
        n, m = obs.path_valid.shape
        data = self._noiseless_data(obs)
        first = np.argmax(obs.path_valid, axis=1)
        out = np.repeat(obs.exo_pose()[:, None, :], m, axis=1)
        for k in range(m):
            row = _observed_row(obs, np.where(obs.path_valid[:, k], k, first), dm.YIELDS)
            dm.step(row, int(action), 0.5, data)
            ok = obs.path_valid[:, k]
            out[ok, k] = _poses(row, n)[ok]
        return out

    def _noiseless_data(self, obs: DrivingObs) -> dm.Data:
        data = self.model_data(obs)
        return data._replace(inputs=data.inputs._replace(params=data.inputs.params._replace(noise=False)))


def _observed_row(obs: DrivingObs, theta: np.ndarray, behaviour: int) -> np.ndarray:
    """A state row of the observed ego and agents, every agent on intention ``theta`` (N,) and ``behaviour``."""
    n = obs.num_slots
    row = np.zeros(dm.state_dim(n))
    _set_ego(row, obs)
    cols = dm.EXO_START + np.arange(n) * dm.EXO_DIM
    row[cols + dm.A_X], row[cols + dm.A_Y] = obs.exo_xy[:, 0], obs.exo_xy[:, 1]
    row[cols + dm.A_H], row[cols + dm.A_V] = obs.exo_heading, obs.exo_speed
    row[cols + dm.A_INTENT] = theta
    row[cols + dm.A_S] = obs.path_s[np.arange(n), theta]
    row[cols + dm.A_BEHAVIOUR] = behaviour
    return row


def _poses(row: np.ndarray, n: int) -> np.ndarray:
    """(n, 3) every agent's x, y [m] and heading [rad] in a state row."""
    cols = dm.EXO_START + np.arange(n) * dm.EXO_DIM
    return np.stack([row[cols + dm.A_X], row[cols + dm.A_Y], row[cols + dm.A_H]], axis=1)


def behaviour_prior(crowd) -> np.ndarray:
    """(NUM_BEHAVIOURS,) the crowd's rates of its agents' behaviours towards the ego (yields, inattentive,
    non-yielding), from a :class:`sim2d.crowd.CrowdConfig`: an agent is inattentive with
    ``p_inattentive``; an attentive one yields little with ``p_nonyielding``.

    The rates are the scene's settings, which the ego knows as it knows the map (as it knows the
    crowd's natural distribution over intentions); which agent behaves how it never observes.
    """
    a, y = float(crowd.p_inattentive), float(crowd.p_nonyielding)
    return np.array([(1.0 - a) * (1.0 - y), a, (1.0 - a) * y])


def _outer(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rows of the joint (V, M * B) from per-row (V, M) and (V, B) distributions, index m * B + b."""
    return (a[:, :, None] * b[:, None, :]).reshape(a.shape[0], -1)


def _set_ego(rows: np.ndarray, obs: DrivingObs) -> None:
    """The observed ego into the ego slots of state rows (..., state_dim); steering stays 0."""
    rows[..., layout.EGO_X], rows[..., layout.EGO_Y] = obs.ego_xy
    rows[..., layout.EGO_HEADING], rows[..., layout.EGO_SPEED] = obs.ego_heading, obs.ego_speed
    rows[..., layout.EGO_PROGRESS] = obs.ego_s


def _rows(x: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Rows restricted to ``mask`` and normalised; a row with no mass left becomes uniform on it."""
    x = np.where(mask, np.maximum(np.asarray(x, dtype=np.float64), 0.0), 0.0)
    total = x.sum(axis=1, keepdims=True)
    uniform = mask / mask.sum(axis=1, keepdims=True)
    return np.where(total > 0, x / np.where(total > 0, total, 1.0), uniform)
