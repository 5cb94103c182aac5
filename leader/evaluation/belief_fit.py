"""Fitting the intention belief to the simulator: record what the belief sees, replay it offline.

The belief's inputs along an episode do not depend on the belief's settings
once the ego's actions are fixed: every step gives the observed poses, each
intention's one-step prediction of the next pose (made from that observation
and the ego's action) and the candidate sets. :func:`record_tracks` drives
protocol jobs (on the training routes) and keeps exactly those, with the true
intention beside them (evaluation only, :mod:`leader.evaluation.truth`).
:func:`replay` then runs :class:`leader.belief.IntentionBelief` under any
:class:`leader.belief.BeliefConfig` over the recorded steps and scores it
with the belief diagnostic's terms (:func:`leader.evaluation.belief_check.belief_stats`),
so a setting is judged by the same numbers ``leader eval --diagnose belief``
reports, at a few milliseconds per episode instead of a planner run.

:func:`residuals` measures what the likelihood's widths should be: the error
of the *true* intention's prediction, in position and heading, per agent type.
:func:`fit_belief` picks the settings that minimise the replayed log-loss.

    tracks = record_tracks(jobs)                 # training-route jobs under DESPOT-Uniform
    residuals(tracks)                            # the true intention's one-step errors, by type
    best, table = fit_belief(tracks)             # BeliefConfig with the lowest log-loss
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from leader.belief import BeliefConfig, IntentionBelief
from leader.evaluation.belief_check import BeliefTally, CandidateAge, belief_stats
from leader.observation import BIKE, CAR, PEDESTRIAN

TYPE_NAMES = {CAR: "car", BIKE: "bike", PEDESTRIAN: "pedestrian"}


@dataclass(frozen=True)
class Step:
    """What the belief saw at one decision, and the truth. N slots, M intentions.

    Attributes:
        ids, versions: (N,) agent ids (-1 empty) and candidate-set versions.
        valid: (N, M) bool, valid intentions of real agents.
        pose: (N, 3) observed x [m], y [m], heading [rad].
        prediction: (N, M, 3) each intention's prediction of the next pose.
        prior: (N, M) the crowd's natural distribution over the candidates.
        kind: (N,) agent type.
        truth: (N, M) one-hot true intention (evaluation only).
    """

    ids: np.ndarray
    versions: np.ndarray
    valid: np.ndarray
    pose: np.ndarray
    prediction: np.ndarray
    prior: np.ndarray
    kind: np.ndarray
    truth: np.ndarray


def record_tracks(jobs, progress=None) -> list[list[Step]]:
    """Drive ``jobs`` (protocol jobs) and keep every step's belief inputs and truth, one list per episode."""
    from leader.evaluation.protocol import job_episode
    from leader.evaluation.truth import true_intentions

    out = []
    for job in jobs:
        ep = job_episode(job, job.steps)
        steps = []
        while not ep.done:
            truth = true_intentions(ep)
            rec = ep.step()
            z = rec.obs
            valid = z.path_valid & z.exo_valid[:, None]
            steps.append(Step(ids=z.exo_id.copy(), versions=z.path_version.copy(), valid=valid,
                              pose=z.exo_pose(), prediction=ep.planner.predict(z, rec.action),
                              prior=z.path_prior, kind=z.exo_type.copy(), truth=truth))
        out.append(steps)
        if progress is not None:
            progress(job)
    return out


def replay(tracks: list[list[Step]], config: BeliefConfig, name: str = "replay") -> BeliefTally:
    """The belief diagnostic of ``config`` on recorded tracks (the same terms as ``--diagnose belief``)."""
    tally = BeliefTally(name)
    m = tracks[0][0].valid.shape[1] if tracks and tracks[0] else 1
    for steps in tracks:
        belief = IntentionBelief(m, config)
        ages = CandidateAge()
        for t, s in enumerate(steps):
            b = belief.update(s.ids, s.versions, s.valid, s.pose, prior=s.prior)
            belief.predict(s.ids, s.prediction)
            age = ages(t, s.ids, s.versions, s.valid.any(axis=1))
            tally.add(belief_stats(b, s.truth, s.valid, s.kind, age))
        tally.episodes += 1
        tally.steps += len(steps)
    return tally


def residuals(tracks: list[list[Step]]) -> dict:
    """The true intention's one-step prediction errors, per agent type.

    For every agent seen at consecutive decisions with the same candidate
    set, the pose it was observed at against the pose its true intention
    predicted one step before. Also the same for the *other* valid
    intentions, and the share of those whose prediction lies within 0.05 m
    and 1 deg of the truth's (paths that still coincide there).

    Returns:
        ``{type: {count, position_rms [m], position_p50/p90/p99 [m],
        heading_rms [deg], heading_p50/p90/p99 [deg], other_position_p50 [m],
        other_heading_p50 [deg], coinciding_share}}``.
    """
    rows = {k: dict(dp=[], dh=[], odp=[], odh=[], same=[]) for k in TYPE_NAMES}
    for steps in tracks:
        for prev, cur in zip(steps, steps[1:]):
            where = {int(a): i for i, a in enumerate(prev.ids) if a >= 0}
            for j, aid in enumerate(cur.ids):
                i = where.get(int(aid))
                if aid < 0 or i is None or prev.versions[i] != cur.versions[j] or not prev.truth[i].any():
                    continue
                k = int(np.argmax(prev.truth[i]))
                pred = prev.prediction[i]
                d = np.hypot(*(pred[:, :2] - cur.pose[j, :2]).T)
                h = np.abs((pred[:, 2] - cur.pose[j, 2] + np.pi) % (2 * np.pi) - np.pi)
                r = rows[int(cur.kind[j])]
                r["dp"].append(d[k])
                r["dh"].append(h[k])
                others = np.flatnonzero(prev.valid[i] & (np.arange(len(d)) != k))
                for o in others:
                    close = np.hypot(*(pred[o, :2] - pred[k, :2])) < 0.05 and abs(
                        (pred[o, 2] - pred[k, 2] + np.pi) % (2 * np.pi) - np.pi) < math.radians(1.0)
                    r["same"].append(close)
                    if not close:
                        r["odp"].append(d[o])
                        r["odh"].append(h[o])
    out = {}
    for k, r in rows.items():
        dp, dh = np.asarray(r["dp"]), np.degrees(np.asarray(r["dh"]))
        if not len(dp):
            continue
        q = lambda x, p: float(np.percentile(x, p)) if len(x) else None  # noqa: E731
        out[TYPE_NAMES[k]] = dict(
            count=len(dp), position_rms=float(np.sqrt(np.mean(dp ** 2))), position_p50=q(dp, 50),
            position_p90=q(dp, 90), position_p99=q(dp, 99), heading_rms=float(np.sqrt(np.mean(dh ** 2))),
            heading_p50=q(dh, 50), heading_p90=q(dh, 90), heading_p99=q(dh, 99),
            other_position_p50=q(np.asarray(r["odp"]), 50), other_heading_p50=q(np.degrees(np.asarray(r["odh"])), 50),
            coinciding_share=float(np.mean(r["same"])) if r["same"] else None)
    return out


def fit_belief(tracks: list[list[Step]], base: BeliefConfig = BeliefConfig(), grid: dict | None = None):
    """The settings in ``grid`` (name -> values, a full product over ``base``) with the lowest replayed log-loss.

    Returns:
        ``(best config, table)``; the table lists every setting tried with its
        log-loss, Brier score, truth-under-0.01 share and favourite error rate.
    """
    grid = grid or {}
    names = list(grid)
    table = []
    best, best_loss = base, math.inf
    for values in itertools.product(*(grid[n] for n in names)):
        config = replace(base, **dict(zip(names, values)))
        s = replay(tracks, config).summary()
        row = dict(zip(names, values), log_loss=s["log_loss"], brier=s["brier"],
                   truth_below_0_01=s["truth_below_0_01"], favourite_wrong=s["favourite_wrong"])
        table.append(row)
        if s["log_loss"] is not None and s["log_loss"] < best_loss:
            best, best_loss = config, s["log_loss"]
    return best, table


# The settings ``leader eval --diagnose belief-fit`` tries: widths around the
# measured one-step errors (``residuals``), floors from the reference code's
# 0.001 up to a heavy tail, and mixing rates (a full product).
FIT_GRID = dict(
    natural_prior=(False, True),
    sigma_position=(0.035, 0.05, 0.1),
    sigma_heading=tuple(math.radians(d) for d in (5.0, 20.0, 30.0)),
    floor=(0.001, 0.05, 0.2, 0.3),
    mix=(0.0, 0.02, 0.05),
)


def fit_report(tracks: list[list[Step]], grid: dict | None = None, base: BeliefConfig = BeliefConfig()) -> dict:
    """The fit on recorded tracks: the residuals, the base and best settings with their scores, the grid's table."""
    best, table = fit_belief(tracks, base, FIT_GRID if grid is None else grid)
    return dict(episodes=len(tracks), steps=sum(len(s) for s in tracks), residuals=residuals(tracks),
                base=asdict(base), base_scores=replay(tracks, base, "base").summary(),
                best=asdict(best), best_scores=replay(tracks, best, "best").summary(), grid=table)


def short_report(report: dict) -> dict:
    """One line of a fit: the best settings and the scores before and after."""
    keys = ("log_loss", "brier", "truth_below_0_01", "favourite_wrong")
    return dict(episodes=report["episodes"], best=report["best"],
                base_scores={k: report["base_scores"][k] for k in keys},
                best_scores={k: report["best_scores"][k] for k in keys})
