"""The closed loop: observe, update the belief, attend, plan, act, step the world.

:class:`Episode` drives one route of a scene with one attention and records,
per step, exactly what the learner consumes: the belief b, the observation z,
the attention q, the action and the planner's value V-hat (plus the reward,
collisions, speed and decision latency that the metrics need). Each new
collision is classified at its step (:class:`Contact`): where it lay around
the ego, who closed the gap, and whether it counts against the ego
(:func:`leader.metrics.at_fault`).

    ep = Episode(scene, route, leader.attention.make_attention("ttc"), DriveConfig(), seed=1)
    while not ep.done:
        record = ep.step()
    metrics = ep.metrics()
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from leader import metrics as metrics_mod
from leader.belief import BeliefConfig, IntentionBelief
from leader.despot.config import PlannerConfig
from leader.driving import model as dm
from leader.driving import reward as reward_mod
from leader.driving.observe import observe
from leader.driving.planner import LEADER_PLANNER, DrivingPlanner
from leader.metrics import EpisodeMetrics, episode_metrics
from leader.observation import DrivingObs
from sim2d import collision as collision_mod
from sim2d import crowd as crowd_mod
from sim2d import world as world_mod
from sim2d.scene import Route, Scene

@dataclass(frozen=True)
class DriveConfig:
    """An episode's settings.

    Attributes:
        max_steps: the episode ends after this many decisions (3 per second).
        goal_tolerance: the episode ends when the ego is this close to its
            route's end [m].
        num_slots: exo-agents the planner observes (N).
        planner: the IS-DESPOT settings (K, depth, budget, ...).
        belief: the intention belief's likelihood.
        sim: the simulator's settings.
        light_rollouts: the planner's default-policy rollouts step a crowd whose agents avoid
            the ego but not each other (:func:`leader.driving.model.rollout`: about 1.5 times
            as fast a rollout step with 20 agents); the search tree's steps stay the full model.
    """

    max_steps: int = 240
    goal_tolerance: float = 5.0
    num_slots: int = 20
    planner: PlannerConfig = LEADER_PLANNER
    belief: BeliefConfig = BeliefConfig()
    sim: world_mod.SimConfig = world_mod.SimConfig()
    light_rollouts: bool = False

    def __post_init__(self):
        if self.max_steps < 1 or self.num_slots < 1:
            raise ValueError("max_steps and num_slots must be at least 1")
        if not self.goal_tolerance >= 0:
            raise ValueError("goal_tolerance must be non-negative")

    def with_trials(self, trials: int) -> "DriveConfig":
        """The same settings with a fixed trial budget instead of the clock."""
        return dataclasses.replace(self, planner=dataclasses.replace(self.planner, max_trials=int(trials),
                                                                     time_per_move=None))

    def with_searches(self, searches: int) -> "DriveConfig":
        """The same settings with ``searches`` independent searches per decision, side by side
        (:attr:`leader.despot.config.PlannerConfig.searches`)."""
        return dataclasses.replace(self, planner=dataclasses.replace(self.planner, searches=int(searches)))

    def with_scenarios(self, num: int) -> "DriveConfig":
        """The same settings with ``num`` scenarios per search (K)."""
        return dataclasses.replace(self, planner=dataclasses.replace(self.planner, num_scenarios=int(num)))

    def with_time(self, seconds: float) -> "DriveConfig":
        """The same settings with a wall-clock budget per decision [s]."""
        return dataclasses.replace(self, planner=dataclasses.replace(self.planner, time_per_move=float(seconds),
                                                                     max_trials=None))


@dataclass(frozen=True, eq=False)
class StepRecord:
    """One decision of the closed loop.

    Attributes:
        t: step index.
        belief: (N, M) b.
        obs: z.
        q: (N, M) the attention used.
        action: ACC, CUR or DEC.
        value: the planner's V-hat.
        trials: search trials spent.
        latency_s: time from observation to action (belief, attention, search) [s].
        reward: the step's reward in the world (the POMDP's reward function).
        collisions: new ego-exo collisions during the step.
        at_fault_collisions: how many of them count against the ego (:attr:`Contact.at_fault`).
        ego_xy: (2,) ego position after the step [m].
        speed: ego speed after the step [m/s].
        behaviour: (N, B) the behaviour belief and (N, B) the attention's proposal over the
            agents' behaviours towards the ego, where the attention attends over them; else None.
    """

    t: int
    belief: np.ndarray
    obs: DrivingObs
    q: np.ndarray
    action: int
    value: float
    trials: int
    latency_s: float
    reward: float
    collisions: int
    at_fault_collisions: int
    ego_xy: np.ndarray
    speed: float
    behaviour: tuple[np.ndarray, np.ndarray] | None = None


class StepStart:
    """What a step's new collisions are classified by, of the world just before the step (copies: the
    step updates the state in place): the ego vector (``EGO_DIM``,), the agents' centres (n, 2) [m]
    and headings (n,) [rad], by slot."""

    __slots__ = ("ego", "xy", "heading")

    def __init__(self, state: world_mod.WorldState):
        self.ego = state.ego.copy()
        self.xy, self.heading = state.exo.xy.copy(), state.exo.heading.copy()


@dataclass(frozen=True)
class Contact:
    """One new ego-exo collision of a step: its geometry and whether it counts against the ego.

    The geometry is the world's just before the step, while the two boxes were
    still apart (the step moves both by up to a few metres, and the world does
    not stop bodies that overlap).

    Attributes:
        agent_id: the agent's id.
        slot: its slot in the crowd's arrays (an agent in contact after a step held its slot before
            it: the crowd clears the contact flag of a slot it fills).
        bearing_deg, face: where the agent's centre lay around the ego's box
            (:func:`leader.metrics.contact_face`).
        gap_before: the box gap between the two [m].
        ego_closes, agent_closes: how much of that gap each one's own motion over the step closed,
            the other held where it was (the gap less the gap with that one moved) [m].
        ego_speed_before, ego_speed_after: the ego's speed [m/s].
        at_fault: :func:`leader.metrics.at_fault` of the speed after the step, the face and the closing.
    """

    agent_id: int
    slot: int
    bearing_deg: float
    face: str
    gap_before: float
    ego_closes: float
    agent_closes: float
    ego_speed_before: float
    ego_speed_after: float
    at_fault: bool


def contact(before: StepStart, state: world_mod.WorldState, agent_id: int) -> Contact:
    """The :class:`Contact` of agent ``agent_id``, in contact with the ego after the step from ``before``
    to ``state``."""
    exo = state.exo
    i = int(np.flatnonzero(exo.valid & (exo.agent_id == agent_id))[0])
    xy, heading = before.xy[i], float(before.heading[i])
    motion = [world_mod.EGO_X, world_mod.EGO_Y, world_mod.EGO_HEADING, world_mod.EGO_SPEED]
    ex, ey, eh, ev = before.ego[motion]
    el, ew = before.ego[[world_mod.EGO_LENGTH, world_mod.EGO_WIDTH]]
    al, aw = exo.length[i], exo.width[i]
    bearing, face = metrics_mod.contact_face((ex, ey), eh, el, ew, xy)
    gap = collision_mod.box_separation(ex, ey, eh, el, ew, xy[0], xy[1], heading, al, aw)
    ax, ay, ah, speed = state.ego[motion]
    ego_closes = gap - collision_mod.box_separation(ax, ay, ah, el, ew, xy[0], xy[1], heading, al, aw)
    agent_closes = gap - collision_mod.box_separation(ex, ey, eh, el, ew, exo.xy[i, 0], exo.xy[i, 1],
                                                      exo.heading[i], al, aw)
    return Contact(agent_id=int(agent_id), slot=i, bearing_deg=bearing, face=face, gap_before=float(gap),
                   ego_closes=float(ego_closes), agent_closes=float(agent_closes), ego_speed_before=float(ev),
                   ego_speed_after=float(speed),
                   at_fault=metrics_mod.at_fault(float(speed), face, float(ego_closes), float(agent_closes)))


# One compiled planner per simulator settings and search shape, shared by episodes.
_PLANNERS: dict = {}


def planner_for(sim: world_mod.Simulator, config: DriveConfig) -> DrivingPlanner:
    """A planner for ``sim``'s world, compiled once per settings and reused by later episodes."""
    key = (config.sim, config.num_slots, config.planner, config.light_rollouts)
    planner = _PLANNERS.get(key)
    if planner is None:
        planner = _PLANNERS[key] = DrivingPlanner(sim, config.planner, config.num_slots,
                                                  light_rollouts=config.light_rollouts)
    planner.bind(sim)
    return planner


def crowd_config(crowd) -> crowd_mod.CrowdConfig:
    """A crowd as :class:`sim2d.crowd.CrowdConfig` (a scene's crowd table or one already)."""
    return crowd if isinstance(crowd, crowd_mod.CrowdConfig) else crowd_mod.CrowdConfig.from_table(crowd)


class WorldLoop:
    """The world side of the closed loop: one route of a scene, stepped with the ego's acceleration.

    It owns the world, its random streams, the collisions (each new one
    classified at its step: :attr:`contacts`) and the episode's end; :class:`Episode` adds the belief, the attention and the
    planner on top, and a reinforcement-learning environment drives it
    directly, so both see the same world, crowd, collisions and end.

    Randomness: ``SeedSequence([seed, route.seed])`` spawns the world's
    streams and a second seed (``plan_seed``) for whoever decides.

    ``sim``: a :class:`sim2d.world.Simulator` to reuse, built on the scene's
    lane graph with ``config.sim`` and this episode's crowd (a simulator keeps
    no episode state, and building its map arrays takes tens of ms, which an
    environment that resets often saves); None builds one.
    """

    def __init__(self, scene: Scene, route: Route, config: DriveConfig = DriveConfig(), seed: int = 0,
                 crowd: dict | None = None, sim: world_mod.Simulator | None = None):
        self.scene, self.route, self.config = scene, route, config
        root = np.random.SeedSequence([int(seed), int(route.seed)])
        world_seed, self.plan_seed = root.spawn(2)
        table = crowd or scene.crowd_for(route)
        if sim is None:
            sim = world_mod.Simulator(scene.lane_graph(), config.sim, table)
        elif sim.graph is not scene.lane_graph() or sim.config != config.sim or sim.crowd != crowd_config(table):
            raise ValueError(f"WorldLoop: the simulator given was built for another map, settings or crowd than "
                             f"route {route.name!r} of scene {scene.name!r} with these settings")
        self.sim = sim
        self.streams = world_mod.make_streams(world_seed)
        self.state = self.sim.reset(scene.route_path(route), self.streams)
        self.start_xy = self.state.ego[[world_mod.EGO_X, world_mod.EGO_Y]].copy()
        self._in_contact: set[int] = set()
        self.contacts: tuple[Contact, ...] = ()
        """The new collisions of the last step, by agent id."""
        self.num_steps = 0
        self.done = False

    @property
    def route_length(self) -> float:
        """Length of the ego's route [m] (as its progress measures it)."""
        return self.sim.route_length(self.state)

    @property
    def at_goal(self) -> bool:
        """The ego is within ``goal_tolerance`` of its route's end."""
        progress = float(self.state.ego[world_mod.EGO_PROGRESS])
        return progress >= self.route_length - self.config.goal_tolerance

    def observe(self) -> DrivingObs:
        return observe(self.state, self.config.sim.ds, self.config.num_slots)

    def advance(self, accel: float) -> tuple[int, float]:
        """One world step with ego acceleration ``accel`` [m/s^2].

        Returns:
            The new ego-exo collisions of the step (agents in contact now and
            not during the step before) and the ego's speed after it [m/s];
            :attr:`contacts` holds each new collision's :class:`Contact`.
        """
        if self.done:
            raise RuntimeError("the episode is over")
        before = StepStart(self.state)
        self.sim.step_inplace(self.state, accel, self.streams)
        hit_ids = set(int(a) for a in self.state.collision_ids)
        self.contacts = tuple(contact(before, self.state, a) for a in sorted(hit_ids - self._in_contact))
        new = len(self.contacts)
        self._in_contact = hit_ids
        self.num_steps += 1
        if self.num_steps >= self.config.max_steps or self.at_goal:
            self.done = True
        return new, float(self.state.ego[world_mod.EGO_SPEED])

    @property
    def at_fault_collisions(self) -> int:
        """How many of the last step's new collisions count against the ego."""
        return sum(c.at_fault for c in self.contacts)

    @property
    def ego_xy(self) -> np.ndarray:
        """(2,) the ego's position [m] (a copy)."""
        return self.state.ego[[world_mod.EGO_X, world_mod.EGO_Y]].copy()


class Episode(WorldLoop):
    """One closed-loop episode of a scene's route with one attention.

    Randomness: one ``SeedSequence(seed)`` spawns the world's streams and the
    planner's; the attention carries its own.
    """

    def __init__(self, scene: Scene, route: Route, attention, config: DriveConfig = DriveConfig(), seed: int = 0,
                 crowd: dict | None = None):
        super().__init__(scene, route, config, seed, crowd)
        self.attention = attention
        self.plan_rng = np.random.default_rng(self.plan_seed)
        self.planner = planner_for(self.sim, config)
        self.belief = IntentionBelief(config.sim.max_candidates, config.belief)
        # A belief over each agent's behaviour towards the ego, for an attention that attends over it.
        self.behaviour_belief = (IntentionBelief(dm.NUM_BEHAVIOURS, dataclasses.replace(config.belief,
                                                                                         natural_prior=True))
                                 if getattr(attention, "behaviour_q", None) is not None else None)
        self.attention.reset()
        self.records: list[StepRecord] = []

    def belief_and_attention(self, z: DrivingObs) -> tuple[np.ndarray, np.ndarray]:
        """The belief b (updated with ``z``) and the attention q the planner gets at this decision, (N, M) each."""
        b = self.update_belief(z)
        return b, self.attention(b, z)

    def model_yielding(self):
        """What the planner's model takes each agent's attention to the ego to be: None, every agent
        attends and yields (the ego cannot observe it; only the evaluation's ceiling says otherwise)."""
        return None

    def update_behaviour_belief(self, z: DrivingObs) -> np.ndarray:
        """The behaviour belief (N, B) after observation ``z``: it starts at the crowd's rates
        (:func:`leader.driving.planner.behaviour_prior`) and weighs each behaviour by how well its
        one-step prediction matched the agent's motion (the intention belief's likelihood)."""
        n = z.num_slots
        valid = np.repeat(z.exo_valid[:, None], dm.NUM_BEHAVIOURS, axis=1)
        prior = np.broadcast_to(self.planner.behaviour_prior, valid.shape)
        return self.behaviour_belief.update(z.exo_id, np.zeros(n, np.int64), valid, z.exo_pose(), prior=prior)

    def update_belief(self, z: DrivingObs) -> np.ndarray:
        """The intention belief b (N, M) after observation ``z``."""
        return self.belief.update(z.exo_id, z.path_version, z.path_valid & z.exo_valid[:, None], z.exo_pose(),
                                  prior=z.path_prior)

    def step(self) -> StepRecord:
        """One decision and one world step."""
        if self.done:
            raise RuntimeError("the episode is over")
        t0 = time.perf_counter()
        z = self.observe()
        yielding = self.model_yielding()
        behaviour = None
        attend = getattr(self.attention, "attend", None)
        if yielding is None and self.behaviour_belief is not None and attend is not None:
            # An attention that proposes intentions and behaviours at once (a generator over both).
            b = self.update_belief(z)
            b_beh = self.update_behaviour_belief(z)
            q, q_beh = attend(b, b_beh, z)
            behaviour = (b_beh, q_beh)
            result = self.planner.plan(z, b, q, self.plan_rng, behaviour=behaviour)
        else:
            b, q = self.belief_and_attention(z)
            if yielding is not None:
                result = self.planner.plan(z, b, q, self.plan_rng, yielding)
            elif self.behaviour_belief is not None:
                b_beh = self.update_behaviour_belief(z)
                behaviour = (b_beh, self.attention.behaviour_q(b_beh, z))
                result = self.planner.plan(z, b, q, self.plan_rng, behaviour=behaviour)
            else:
                result = self.planner.plan(z, b, q, self.plan_rng)
        self.belief.predict(z.exo_id, self.planner.predict(z, result.action))
        if behaviour is not None:
            likeliest = np.argmax(b, axis=1)
            self.behaviour_belief.predict(z.exo_id, self.planner.predict_behaviours(z, result.action, likeliest))
        latency = time.perf_counter() - t0
        new, v = self.advance(reward_mod.acceleration(result.action))
        reward = reward_mod.reward(v, self.config.sim.ego_v_max, result.action, new > 0)
        rec = StepRecord(t=len(self.records), belief=b, obs=z, q=q, action=int(result.action),
                         value=float(result.value), trials=int(result.trials), latency_s=latency, reward=reward,
                         collisions=new, at_fault_collisions=self.at_fault_collisions, ego_xy=self.ego_xy,
                         speed=v, behaviour=behaviour)
        self.records.append(rec)
        return rec

    def fork(self, attention=None) -> "Episode":
        """A copy of this episode as it stands, to be stepped on its own: the world, its random
        streams, the beliefs, the planner's stream and the records so far are copies; the scene,
        the simulator and the compiled planner are shared (neither keeps episode state).

        Stepped with the same attention, the fork repeats this episode step for step, bit for bit.
        ``attention``: the fork's attention from here on, instead of a copy of this one's (it is
        not reset: an attention with a history continues from the one it has).

        Raises:
            ValueError: the attention proposes behaviours and this episode keeps no behaviour
                belief, or the other way round (the planner's model would change mid-episode).
        """
        import copy

        if attention is not None and ((getattr(attention, "behaviour_q", None) is not None)
                                      != (self.behaviour_belief is not None)):
            raise ValueError("Episode.fork: the attention given and the episode's must both propose "
                             "behaviours or both not (the episode keeps a behaviour belief only for the former)")
        twin = copy.copy(self)
        for name in ("streams", "state", "start_xy", "_in_contact", "belief", "behaviour_belief", "plan_rng"):
            setattr(twin, name, copy.deepcopy(getattr(self, name)))
        twin.attention = copy.deepcopy(self.attention) if attention is None else attention
        twin.records = list(self.records)
        return twin

    def run(self, progress=None) -> EpisodeMetrics:
        """Step until done; ``progress(record)`` is called after each step."""
        while not self.done:
            rec = self.step()
            if progress is not None:
                progress(rec)
        return self.metrics()

    def metrics(self) -> EpisodeMetrics:
        r = self.records
        return episode_metrics(
            actions=[x.action for x in r], rewards=[x.reward for x in r], speeds=[x.speed for x in r],
            positions=[self.start_xy] + [x.ego_xy for x in r], collisions=[x.collisions for x in r],
            latencies=[x.latency_s for x in r],
            at_fault_collisions=[x.at_fault_collisions for x in r])

