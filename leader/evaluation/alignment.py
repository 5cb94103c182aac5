"""Does the paper's objective point towards safety here? Each attention's V-hat against its closed-loop driving.

LEADER's generator G is trained to minimise V-hat, the value IS-DESPOT's
search gives the root under G's attention q (the paper's minimax objective,
section 4). That is a good direction only if an attention with a lower V-hat
also drives more safely in the closed loop. This module measures both sides
for the hand-made attentions, on the same decisions and the same episodes:

- **V-hat at the same decisions.** Along a reference planner's episodes (the
  protocol's jobs: same seeds, routes and crowd as the tables), at every
  ``every``-th decision, the planner plans again from that decision's belief
  and observation under each attention's q, ``replans`` times, the r-th replan
  of every attention with the same random stream (``SeedSequence([seed, t,
  r])``). The mean over replans is the attention's V-hat there; the paired
  differences between attentions come from the same decisions and streams.
- **The closed loop.** Each attention's own evaluation runs (a ``runs.jsonl``
  of ``leader eval`` on the same set and split): at-fault collisions and
  cumulative reward per run.

The objective *follows safety* here when the attentions' order by V-hat is
their order by at-fault collisions (a rank correlation above 0 across the
attentions: lower V-hat, fewer collisions) and the attention of the lowest
mean V-hat, where descending V-hat leads G, is among the safest (its interval
overlaps the safest one's). ``g_picks`` is the share of decisions at which
each attention has the lowest V-hat; with one search's noise much larger
than the differences, it says little. Where it does not, a
generator that minimises V-hat is pushed away from the safer attentions, and
the learning signal has to change before any training budget is spent.

    leader eval --diagnose alignment --contested --split train --runs 20 --every 4 --out results/alignment
    # with --baselines RUNS.jsonl: the closed-loop side from that log (the same set and split)
"""

from __future__ import annotations

import numpy as np

from leader.metrics import summarise

ALIGNMENT_ATTENTIONS = ("uniform_beh", "ttc_beh", "belief_beh", "critical_beh")
"""The hand-made attentions compared by default: every one plans with the behaviour hypotheses (the
reference planner's model), so their V-hats are values of one model under different proposals."""

REFERENCE = "belief_beh"
"""The planner whose episodes give the decisions (q = b with behaviours: the safest hand-made one)."""


def attention_q(attention, rec) -> np.ndarray:
    """``attention``'s q at decision ``rec``: (N, M), or with behaviours (N, M + B), its behaviour
    proposal after the intentions (the behaviour belief for an attention that has none of its own)."""
    from leader.learning.actors import behaviour_proposal

    q = np.asarray(attention(rec.belief, rec.obs), np.float64)
    if rec.behaviour is None:
        return q
    beh = (attention.behaviour_q(rec.behaviour[0], rec.obs) if hasattr(attention, "behaviour_q")
           else behaviour_proposal(rec.behaviour[0], rec.obs))
    return np.concatenate([q, beh], axis=1)


def vhat_at_decisions(jobs, names=ALIGNMENT_ATTENTIONS, every: int = 4, replans: int = 3,
                      progress=None) -> tuple[np.ndarray, list[dict]]:
    """V-hat of each attention ``names`` at every ``every``-th decision of the reference ``jobs``' episodes.

    Returns ``(vhat, where)``: ``vhat`` is decisions x attentions x replans, ``where`` one dict per
    decision (planner, map, route, run, t).

    Raises:
        ValueError: ``every`` or ``replans`` is below 1, or no attention is named.
    """
    from leader.attention import make_attention
    from leader.evaluation.protocol import job_episode
    from leader.learning.actors import plan_with

    if every < 1 or replans < 1:
        raise ValueError(f"every and replans must be at least 1, not {every} and {replans}")
    if not names:
        raise ValueError("name at least one attention to compare")
    attentions = [make_attention(n, evaluation=True) for n in names]
    vhat, where = [], []
    for job in jobs:
        ep = job_episode(job, job.steps)
        for a in attentions:
            a.reset()
        while not ep.done:
            rec = ep.step()
            if rec.t % every:
                continue
            qs = [attention_q(a, rec) for a in attentions]
            seeds = [np.random.SeedSequence([job.seed, rec.t, r]) for r in range(replans)]
            vhat.append([[plan_with(ep.planner, rec, q, np.random.default_rng(s)).value for s in seeds]
                         for q in qs])
            where.append(dict(planner=job.planner, map=job.scene.key, route=job.route, run=job.run, t=int(rec.t)))
        if progress is not None:
            progress(job)
    return np.asarray(vhat, np.float64).reshape(len(vhat), len(names), replans), where


def _mean_2sem(x: np.ndarray) -> tuple[float, float]:
    x = np.asarray(x, np.float64)
    sem = float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else float("nan")
    return float(x.mean()), 2.0 * sem


def _ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 0..n-1 with ties averaged."""
    x = np.asarray(x, np.float64)
    order = np.argsort(x, kind="stable")
    ranks = np.empty(len(x))
    ranks[order] = np.arange(len(x))
    for v in np.unique(x):
        tied = x == v
        ranks[tied] = ranks[tied].mean()
    return ranks


def spearman(a, b) -> float | None:
    """Spearman's rank correlation of two equal-length sequences; None with fewer than 3 or no spread."""
    ra, rb = _ranks(a), _ranks(b)
    if len(ra) < 3 or ra.std() == 0 or rb.std() == 0:
        return None
    return float(np.corrcoef(ra, rb)[0, 1])


def closed_loop(rows: list[dict], names, reference: str = REFERENCE) -> dict:
    """Per attention of ``names`` found in the run log ``rows``: runs, and (mean, 2 SEM) of at-fault
    collisions, all collisions [/1000 steps] and cumulative reward; and the at-fault rate minus the
    ``reference``'s run by run (``at_fault_minus_reference``: mean, 2 SEM, pairs; None without pairs)."""
    from leader.evaluation.tables import paired

    out = {}
    for name in names:
        mine = [r for r in rows if r["planner"] == name]
        if not mine:
            continue
        s = summarise(mine)
        out[name] = dict(runs=s["episodes"], **{k: (s[k], s[k + "_2sem"]) for k in
                                                ("at_fault_per_1000_steps", "collisions_per_1000_steps", "reward")})
        d = paired(rows, name, reference) if name != reference else None
        out[name]["at_fault_minus_reference"] = (
            None if not d or not d["pairs"] or d["at_fault_per_1000_steps"] is None else
            (d["at_fault_per_1000_steps"], d["at_fault_per_1000_steps_2sem"], d["pairs"]))
    return out


def summary(vhat: np.ndarray, names, rows: list[dict] | None = None) -> dict:
    """What the measurement says: V-hat per attention, paired differences to the reference, G's picks,
    and, with the closed-loop run log ``rows``, whether a lower V-hat goes with fewer at-fault collisions.

    ``vhat`` is decisions x attentions x replans, attentions in ``names`` order.
    """
    vhat = np.asarray(vhat, np.float64)
    names = list(names)
    if vhat.ndim != 3 or vhat.shape[1] != len(names):
        raise ValueError(f"vhat must be decisions x {len(names)} attentions x replans, not of shape {vhat.shape}")
    if len(vhat) == 0:
        raise ValueError("no decisions to summarise: the episodes were shorter than one decision")
    mean = vhat.mean(axis=2)  # decisions x attentions
    ref = names.index(REFERENCE) if REFERENCE in names else 0
    picks = np.bincount(np.argmin(mean, axis=1), minlength=len(names)) / len(mean)
    noise = float(vhat.var(axis=2, ddof=1).mean()) if vhat.shape[2] > 1 else None
    out = dict(decisions=int(len(vhat)), replans=int(vhat.shape[2]), attentions=names, reference=names[ref],
               replan_noise_sd=None if noise is None else float(np.sqrt(noise)), vhat={}, loop={})
    for k, name in enumerate(names):
        m, e = _mean_2sem(mean[:, k])
        d, de = _mean_2sem(mean[:, k] - mean[:, ref])
        out["vhat"][name] = dict(mean=m, ci=e, minus_reference=d, minus_reference_ci=de, g_picks=float(picks[k]))
    # G descends the expected V-hat: its direction is the attention of the lowest mean, not the one that
    # wins the most single decisions (those are mostly the search's noise)
    out["g_choice"] = names[int(np.argmin(mean.mean(axis=0)))]
    if rows:
        against_loop(out, rows, lambda n: out["vhat"][n]["mean"])
    return out


def against_loop(out: dict, rows: list[dict], signal_of, **words) -> tuple[list[str], list[float]]:
    """A summary ``out`` (its ``attentions``, ``reference`` and ``g_choice``) set against the closed-loop
    run log ``rows``: adds ``loop``, ``rank_correlation`` (``signal_of(name)``, oriented so that a lower
    value means the safer direction, against the at-fault rates), ``safest``, ``g_choice_among_safest``
    and the ``verdict`` (:func:`verdict` with ``words``). Returns the attentions found in the log and
    their at-fault rates."""
    names, g_choice = out["attentions"], out["g_choice"]
    loop = out["loop"] = closed_loop(rows, names, out["reference"])
    both = [n for n in names if n in loop]
    at_fault = [loop[n]["at_fault_per_1000_steps"][0] for n in both]
    out["rank_correlation"] = spearman([signal_of(n) for n in both], at_fault)
    if both:
        safest = both[int(np.argmin(at_fault))]
        lo = loop[safest]["at_fault_per_1000_steps"]
        out["safest"] = safest
        if g_choice in loop:
            mine = loop[g_choice]["at_fault_per_1000_steps"]
            out["g_choice_among_safest"] = bool(mine[0] - mine[1] <= lo[0] + lo[1])
    out["verdict"] = verdict(out, **words)
    return both, at_fault


def rollouts_at_decisions(jobs, names=ALIGNMENT_ATTENTIONS, every: int = 8, config=None,
                          progress=None) -> tuple[np.ndarray, list[dict]]:
    """The closed-loop signal (:mod:`leader.learning.closed_loop_signal`) of each attention ``names``
    at every ``every``-th decision of the reference ``jobs``' episodes: from that decision's world
    state, one fork per attention drives ``config.horizon`` decisions with it.

    Returns ``(scores, where)``: ``scores`` is decisions x attentions x
    :data:`leader.learning.closed_loop_signal.FIELDS`, ``where`` one dict per decision.

    Raises:
        ValueError: ``every`` is below 1, or no attention is named.
    """
    from leader.attention import make_attention
    from leader.evaluation.protocol import job_episode
    from leader.learning import closed_loop_signal as signal

    config = signal.RolloutConfig() if config is None else config
    if every < 1:
        raise ValueError(f"every must be at least 1, not {every}")
    if not names:
        raise ValueError("name at least one attention to compare")
    out, where = [], []
    for job in jobs:
        ep = job_episode(job, job.steps)
        while not ep.done:
            t = len(ep.records)
            if t % every == 0:
                out.append(signal.scores(ep, [make_attention(n, evaluation=True) for n in names], config))
                where.append(dict(planner=job.planner, map=job.scene.key, route=job.route, run=job.run, t=t))
            ep.step()
        if progress is not None:
            progress(job)
    return np.asarray(out, np.float64).reshape(len(out), len(names), len(signal.FIELDS)), where


def rollout_summary(scores: np.ndarray, names, rows: list[dict] | None = None) -> dict:
    """What the closed-loop signal says: each attention's mean discounted return and at-fault rate
    over its forks, paired differences to the reference, and, with the closed-loop run log ``rows``,
    whether a higher return goes with fewer at-fault collisions in the full episodes.

    ``scores`` is decisions x attentions x (ret, at_fault, collisions, steps), attentions in ``names`` order.
    A generator trained on this signal raises the return: its direction is the attention of the
    highest mean return (``g_choice``).
    """
    scores = np.asarray(scores, np.float64)
    names = list(names)
    if scores.ndim != 3 or scores.shape[1] != len(names) or scores.shape[2] != 4:
        raise ValueError(f"scores must be decisions x {len(names)} attentions x 4, not of shape {scores.shape}")
    if len(scores) == 0:
        raise ValueError("no decisions to summarise: the episodes were shorter than one decision")
    ret, at_fault, steps = scores[..., 0], scores[..., 1], np.maximum(scores[..., 3], 1.0)
    rate = 1000.0 * at_fault / steps
    ref = names.index(REFERENCE) if REFERENCE in names else 0
    spread = np.ptp(ret, axis=1) > 1e-9
    out = dict(decisions=int(len(scores)), attentions=names, reference=names[ref], signal={}, loop={},
               decisions_differing=float(spread.mean()), horizon_steps=float(scores[..., 3].max()))
    for k, name in enumerate(names):
        m, e = _mean_2sem(ret[:, k])
        d, de = _mean_2sem(ret[:, k] - ret[:, ref])
        f, fe = _mean_2sem(rate[:, k])
        fd, fde = _mean_2sem(rate[:, k] - rate[:, ref])
        out["signal"][name] = dict(ret=m, ret_ci=e, ret_minus_reference=d, ret_minus_reference_ci=de,
                                   at_fault_per_1000_steps=f, at_fault_ci=fe, at_fault_minus_reference=fd,
                                   at_fault_minus_reference_ci=fde, forks_at_fault=int(at_fault[:, k].sum()))
    out["g_choice"] = names[int(np.argmax(ret.mean(axis=0)))]
    if rows:
        # above 0: a higher return in the forks goes with fewer at-fault collisions in the full episodes
        both, closed = against_loop(out, rows, lambda n: -out["signal"][n]["ret"], signal="the closed-loop signal",
                                    value="return", above="higher return")
        out["rank_correlation_at_fault"] = spearman([out["signal"][n]["at_fault_per_1000_steps"] for n in both],
                                                    closed)
    return out


def verdict(s: dict, signal: str = "the objective", value: str = "V-hat", above: str = "lower V-hat") -> str:
    """One sentence: does minimising V-hat lead towards the safer attentions here?"""
    from leader.evaluation.tables import label

    rho, g = s.get("rank_correlation"), s["g_choice"]
    pick = f"G's direction (the {'lowest' if value == 'V-hat' else 'highest'} mean {value}) is {label(g)}"
    if rho is None or "g_choice_among_safest" not in s:
        return f"not enough closed-loop runs to tell: {pick}"
    among = ("among the safest" if s["g_choice_among_safest"]
             else f"not among the safest (the safest: {label(s['safest'])})")
    follows = "follows" if rho > 0 and s["g_choice_among_safest"] else "does not follow"
    return (f"{signal} {follows} closed-loop safety: {value} against at-fault collisions across the "
            f"attentions has rank correlation {rho:+.2f} (above 0: {above}, fewer collisions); "
            f"{pick}, {among}")
