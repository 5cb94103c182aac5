"""Where a planner collides: one record per collision, and a class for each.

Replays episodes of the evaluation protocol (the same jobs as the other
diagnoses, hence the same seeds, routes and crowds) step by step. At every
step whose record has ``collisions > 0`` it writes one record per agent that
came into contact with the ego during the step (the episode's own
:attr:`leader.driving.loop.WorldLoop.contacts`, as it counts them). The
geometry is the episode's (:class:`leader.driving.loop.Contact`), taken from
the world just before the step, when the two boxes were still apart (the
step moves both by up to a few metres and the world does not stop bodies
that overlap):

- the ego's speed before and after the step [m/s], its action and the last
  few actions, whether it was braking (action DEC, or slower after the step);
- the agent's id, type, speed [m/s], heading relative to the ego's [deg],
  closing speed along the line between the centres [m/s, > 0: approaching],
  the box gap to the ego [m], and how much of it each one's own motion over
  the step closed (``ego_closes``, ``agent_closes`` [m]: the gap less the gap
  with that one moved and the other held); ``struck_by_agent`` when the
  agent's motion closed more of it than the ego's;
- where the contact is on the ego's box (:func:`leader.metrics.contact_face`):
  the bearing of the agent's centre in the ego frame [deg, 0 ahead, > 0 to
  the left] and the face it lies beyond: ``front``, ``rear``, ``left`` or
  ``right``;
- ``at_fault``: whether the collision counts against the ego
  (:func:`leader.metrics.at_fault`, the rule the episode metrics count by: the
  ego is at fault unless it stood and was struck, or the agent closed on its
  rear or side; what the agent attends to decides nothing);
- the agent's behaviour from the crowd (:mod:`sim2d.crowd`): ``inattentive``
  (it does not see the ego), ``non_yielding`` (it takes less than the full
  avoidance towards the ego), and the kind of its true path (``cut_in`` and
  ``crossing`` when it is a lane change onto the ego's route or a road
  crossing on foot);
- whether the agent was among the planner's observed slots at the decision
  of the step, and there its true intention (through the evaluation-only
  :func:`leader.evaluation.truth.true_intentions`), the favourite of the b the
  planner was given, and b and q on the truth.

Classes (:func:`classify`), the first rule that holds wins; a collision at
the ego's fault is never ``stopped_struck`` or ``rule_breaker``:

1. ``stopped_struck``: not at fault, and the ego was (nearly) standing,
   under :data:`STOPPED_SPEED` after the step, or it was braking and the
   agent struck its rear or its side (``struck_by_agent``). The ego could
   hardly have done more.
2. ``ego_into_agent``: at fault, at the ego's front, and the ego's own
   motion closed the gap (:func:`leader.metrics.ego_closed`): it drove into
   a slower agent ahead, whatever that agent attends to.
3. ``rule_breaker``: not at fault, and the agent is inattentive,
   non-yielding, cutting in or crossing: one of the crowd's rare behaviours
   (rates in ``CrowdConfig``).
4. ``unobserved``: the agent was not among the planner's observed slots.
5. ``misread``: observed, but the b the planner was given did not favour the
   agent's true intention (or the truth was none of its candidates). The
   ceiling's b is the truth, so it has no such collisions unless the truth
   is off its candidates.
6. ``side_swept``: as ``planner`` below, but at the ego's side or rear: the
   ego, on its route, swept into an agent beside it (mostly a bike or a
   pedestrian on the inside of a turn, where the box's rear cuts the corner),
   or one came onto it there. The ego cannot steer off its route; only its
   speed could have helped.
7. ``planner``: the ego was moving, saw the agent ahead and knew (or
   favoured) its intention, and the agent came onto its front (the agent's
   motion closed the gap, else it is ``ego_into_agent``).

A record is also marked ``crowd_suspect`` when it is ``stopped_struck`` by a
rule-abiding agent: a crowd that sees and yields to the ego struck an ego
that was standing or braking, which no setting of the crowd intends.

    leader eval --diagnose collisions --planners oracle,uniform --runs 60 --steps 80 --trials 50 --out OUT
    # OUT/collisions.json: per-collision records and the class counts per planner
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from leader import metrics
from leader.driving import loop, reward
from leader.metrics import FACES, STOPPED_SPEED
from sim2d import intentions
from sim2d import world as world_mod

CLASSES = ("stopped_struck", "ego_into_agent", "rule_breaker", "unobserved", "misread", "side_swept", "planner")
RULE_FLAGS = ("inattentive", "non_yielding", "cut_in", "crossing")
TYPE_NAMES = ("car", "bike", "pedestrian")
RECENT_ACTIONS = 5  # actions kept per record, this step's last
SLOWER = 0.05  # [m/s] an ego this much slower after the step than before it was braking


def wrap_deg(angle: float) -> float:
    """An angle in degrees wrapped to (-180, 180]."""
    a = (angle + 180.0) % 360.0 - 180.0
    return 180.0 if a == -180.0 else a


def classify(record: dict) -> str:
    """The class of one collision record (see the module docstring for the rules and their order).

    Reads ``ego_speed_after``, ``braking``, ``face``, ``struck_by_agent``, ``ego_closes``,
    ``agent_closes``, the flags of :data:`RULE_FLAGS`, ``observed`` and ``belief_right``; whether the
    ego was at fault it decides from them by the metrics' rule (:func:`is_at_fault`).
    """
    side = record["face"] != "front"
    fault = is_at_fault(record)
    if not fault and (record["ego_speed_after"] < STOPPED_SPEED
                      or (record["braking"] and side and record["struck_by_agent"])):
        return "stopped_struck"
    if fault and not side and metrics.ego_closed(record["ego_closes"], record["agent_closes"]):
        return "ego_into_agent"
    if not fault and is_rule_breaker(record):
        return "rule_breaker"
    if not record["observed"]:
        return "unobserved"
    if not record["belief_right"]:
        return "misread"
    return "side_swept" if side else "planner"


def is_at_fault(record: dict) -> bool:
    """:func:`leader.metrics.at_fault` of a record's ego speed after the step, face and closing."""
    return metrics.at_fault(record["ego_speed_after"], record["face"], record["ego_closes"], record["agent_closes"])


def is_rule_breaker(record: dict) -> bool:
    return any(record[f] for f in RULE_FLAGS)


class _Before(loop.StepStart):
    """What the records need of the world just before a step: the episode's own snapshot
    (:class:`leader.driving.loop.StepStart`) and the agents' speeds and the kinds of their true paths,
    by slot (copies: the step updates in place)."""

    __slots__ = ("speed", "path_kind")

    def __init__(self, state):
        super().__init__(state)
        exo = state.exo
        self.speed = exo.speed.copy()
        intent = np.clip(exo.intent, 0, exo.cand_kind.shape[1] - 1)
        self.path_kind = np.take_along_axis(exo.cand_kind, intent[:, None], axis=1)[:, 0].copy()


def _agent_record(state, before: _Before, hit: loop.Contact, rec, truth: np.ndarray, actions: list[int]) -> dict:
    """One collision's record: the episode's :class:`leader.driving.loop.Contact` and what the evaluation adds."""
    exo = state.exo
    i = hit.slot
    xy, heading, speed = before.xy[i], float(before.heading[i]), float(before.speed[i])
    e = before.ego
    ex, ey, eh, ev = e[world_mod.EGO_X], e[world_mod.EGO_Y], e[world_mod.EGO_HEADING], e[world_mod.EGO_SPEED]
    rx, ry = xy[0] - ex, xy[1] - ey
    d = max(math.hypot(rx, ry), 1e-9)
    rvx = speed * math.cos(heading) - ev * math.cos(eh)
    rvy = speed * math.sin(heading) - ev * math.sin(eh)
    path_kind = int(before.path_kind[i])
    z = rec.obs
    slots = np.flatnonzero(z.exo_valid & (z.exo_id == hit.agent_id))
    out = dict(agent_id=hit.agent_id, agent_type=TYPE_NAMES[int(exo.kind[i])],
               ego_speed_before=hit.ego_speed_before, ego_speed_after=float(rec.speed),
               action=reward.ACTION_NAMES[rec.action], recent_actions=[reward.ACTION_NAMES[a] for a in actions],
               braking=bool(rec.action == reward.DEC or rec.speed < ev - SLOWER),
               agent_speed=speed, relative_heading_deg=wrap_deg(math.degrees(heading - eh)),
               closing_speed=float(-(rvx * rx + rvy * ry) / d), gap_before=hit.gap_before,
               ego_closes=hit.ego_closes, agent_closes=hit.agent_closes,
               struck_by_agent=bool(hit.agent_closes > hit.ego_closes),
               bearing_deg=hit.bearing_deg, face=hit.face, at_fault=hit.at_fault,
               inattentive=not bool(exo.sees_ego[i]), non_yielding=bool(exo.ego_resp[i] < 1.0),
               cut_in=path_kind == intentions.CUT_IN, crossing=path_kind == intentions.CROSS,
               path_kind=intentions.KIND_NAMES[path_kind] if path_kind >= 0 else None,
               observed=bool(len(slots)), slot=None, true_intention=None, belief_favourite=None,
               belief_on_truth=None, q_on_truth=None, num_intentions=None, belief_right=False)
    if len(slots):
        k = int(slots[0])
        valid = z.path_valid[k]
        b = np.where(valid, rec.belief[k], -1.0)
        fav = int(np.argmax(b))
        out.update(slot=k, belief_favourite=fav, num_intentions=int(valid.sum()))
        if truth[k].any():
            t = int(np.argmax(truth[k]))
            out.update(true_intention=t, belief_on_truth=float(rec.belief[k, t]), q_on_truth=float(rec.q[k, t]),
                       belief_right=fav == t)
    out["class"] = classify(out)
    out["crowd_suspect"] = out["class"] == "stopped_struck" and not is_rule_breaker(out)
    return out


def episode_collisions(ep, context: dict | None = None) -> list[dict]:
    """Drive ``ep`` (a :class:`leader.driving.loop.Episode`, not yet stepped) to its end; its collision records.

    ``context`` (planner, map, route, run, seed) is put at the head of every record.
    """
    from leader.evaluation.truth import true_intentions

    out = []
    while not ep.done:
        truth = true_intentions(ep)  # rows are the slots of this step's observation
        before = _Before(ep.state)
        rec = ep.step()
        if not rec.collisions:
            continue
        actions = [r.action for r in ep.records[-RECENT_ACTIONS:]]
        for hit in ep.contacts:
            out.append(dict(context or {}, t=rec.t, **_agent_record(ep.state, before, hit, rec, truth, actions)))
    return out


@dataclass
class CollisionTally:
    """One planner's collision records and its episode and step counts."""

    planner: str
    episodes: int = 0
    steps: int = 0
    episodes_with_collision: int = 0
    records: list = field(default_factory=list)

    def summary(self) -> dict:
        """Counts per class, per face and per agent type; the class shares; the crowd suspects; the
        collisions at the ego's fault (``at_fault``, ``at_fault_per_1000_steps``)."""
        n = len(self.records)
        at_fault = sum(1 for r in self.records if r["at_fault"])

        def count(key, names):
            return {name: sum(1 for r in self.records if r[key] == name) for name in names}

        classes = count("class", CLASSES)
        return dict(planner=self.planner, episodes=self.episodes, steps=self.steps, collisions=n,
                    collisions_per_1000_steps=1000.0 * n / max(self.steps, 1),
                    at_fault=at_fault, at_fault_per_1000_steps=1000.0 * at_fault / max(self.steps, 1),
                    episodes_with_collision=self.episodes_with_collision,
                    classes=classes, class_shares={k: v / n if n else None for k, v in classes.items()},
                    crowd_suspect=sum(1 for r in self.records if r["crowd_suspect"]),
                    faces=count("face", FACES), agent_types=count("agent_type", TYPE_NAMES),
                    flags={f: sum(1 for r in self.records if r[f]) for f in RULE_FLAGS})


def collisions(jobs, progress=None, make_episode=None) -> dict[str, CollisionTally]:
    """Replay ``jobs`` (protocol jobs) and record every collision, per planner.

    ``make_episode(job)`` builds a job's episode (default: the protocol's own
    :func:`leader.evaluation.protocol.job_episode`, capped at ``job.steps``).
    """
    from leader.evaluation.protocol import job_episode

    build = make_episode or (lambda job: job_episode(job, job.steps))
    out: dict[str, CollisionTally] = {}
    for job in jobs:
        tally = out.setdefault(job.planner, CollisionTally(job.planner))
        ep = build(job)
        context = dict(planner=job.planner, map=job.scene.key, route=job.route, run=job.run, seed=job.seed)
        found = episode_collisions(ep, context)
        tally.records.extend(found)
        tally.episodes += 1
        tally.steps += len(ep.records)
        tally.episodes_with_collision += int(bool(found))
        if progress is not None:
            progress(job)
    return out


def payload(tallies: dict[str, CollisionTally], settings: dict) -> dict:
    """``OUT/collisions.json``: the settings, each planner's summary and every collision record."""
    return dict(settings=settings, planners=[t.summary() for t in tallies.values()],
                collisions=[r for t in tallies.values() for r in t.records])


def short_summary(summary: dict) -> dict:
    """One line of a planner's summary: its counts and classes."""
    keys = ("planner", "episodes", "steps", "collisions", "at_fault", "episodes_with_collision", "classes",
            "crowd_suspect")
    return {k: summary[k] for k in keys}
