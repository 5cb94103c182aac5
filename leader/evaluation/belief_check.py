"""How good the intention belief is: b against the true intention at every decision.

Replays episodes of the evaluation protocol (the same jobs as the other
diagnoses, hence the same seeds, routes and crowds) step by step and scores
the belief b of every *contested* agent (two or more valid intentions)
against its true intention, read through the evaluation-only
:func:`leader.evaluation.truth.true_intentions`:

- log-loss ``-ln max(b_true, 1e-12)``;
- Brier score ``sum over the valid intentions of (b - onehot)^2``;
- the share of agent-decisions where the truth gets under 0.01;
- the favourite's error rate (``argmax b`` is not the truth; a tie goes to
  the first intention, so an agent whose belief has just restarted counts as
  right when its truth is its first candidate);
- a reliability table: agent-decisions binned by ``max b`` (below 0.5, then
  0.5-0.6, ..., 0.9-1.0), each bin's mean ``max b`` and its accuracy.

All of them overall, by agent type (car, bike, pedestrian) and by the
agent's age: decisions since its candidate set last changed (its path
version; the belief restarts there). Each decision gives sums and counts
over a (type, age) grid, so runs and workers pool by adding them.

    leader eval --diagnose belief --split train --runs 15 --steps 80 --out results/belief   # OUT/belief_check.json
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from leader.evaluation.diagnostics import CONTESTED_MIN
from leader.observation import BIKE, CAR, PEDESTRIAN

PROB_CLIP = 1e-12  # b is clipped here before the log
TRUTH_LOW = 0.01  # "the truth gets under 0.01"
TYPE_NAMES = {CAR: "car", BIKE: "bike", PEDESTRIAN: "pedestrian"}
AGE_STARTS = (0, 3, 6, 12)  # age bins 0-2, 3-5, 6-11, 12+ decisions
RELIABILITY_EDGES = (0.5, 0.6, 0.7, 0.8, 0.9)  # bins below 0.5, 0.5-0.6, ..., 0.9-1.0
SUM_KEYS = ("contested", "log_loss", "brier", "truth_low", "favourite_wrong", "truth_missing")
RELIABILITY_KEYS = ("count", "max_b", "correct")


def age_bin_names() -> list[str]:
    ends = [f"{a}-{b - 1}" for a, b in zip(AGE_STARTS, AGE_STARTS[1:])]
    return ends + [f"{AGE_STARTS[-1]}+"]


def reliability_bin_names() -> list[str]:
    edges = RELIABILITY_EDGES + (1.0,)
    return [f"<{edges[0]:.1f}"] + [f"{a:.1f}-{b:.1f}" for a, b in zip(edges, edges[1:])]


def _grid(extra: tuple = ()) -> np.ndarray:
    return np.zeros((len(TYPE_NAMES), len(AGE_STARTS)) + extra)


def belief_stats(belief: np.ndarray, truth: np.ndarray, valid: np.ndarray, exo_type: np.ndarray,
                 age: np.ndarray) -> dict:
    """One decision's belief scores as sums and counts on the (type, age bin) grid.

    Args:
        belief: (N, M) b.
        truth: (N, M) one-hot true intention (:func:`leader.evaluation.truth.true_intentions`).
        valid: (N, M) bool, the valid intentions of real agents.
        exo_type: (N,) CAR, BIKE or PEDESTRIAN.
        age: (N,) decisions since each agent's candidate set last changed.

    Returns:
        ``contested``, ``log_loss``, ``brier``, ``truth_low``,
        ``favourite_wrong``, ``truth_missing`` (contested agents whose true
        path is none of their valid candidates; they are left out of the
        scores): arrays (types, age bins); and ``reliability``: an array
        (types, age bins, reliability bins, 3) of count, sum of max b and
        favourite right, per bin of max b.
    """
    valid = np.asarray(valid, dtype=bool)
    b = np.where(valid, belief, 0.0)
    t = np.where(valid, truth, 0.0) > 0.5
    contested = valid.sum(axis=1) >= CONTESTED_MIN
    out = {k: _grid() for k in SUM_KEYS}
    out["reliability"] = _grid((len(RELIABILITY_EDGES) + 1, len(RELIABILITY_KEYS)))
    if not contested.any():
        return out
    kind = np.asarray(exo_type, dtype=np.int64)
    age_bin = np.searchsorted(AGE_STARTS, np.asarray(age), side="right") - 1
    known = contested & t.any(axis=1)
    missing = contested & ~known
    np.add.at(out["truth_missing"], (kind[missing], age_bin[missing]), 1.0)
    if not known.any():
        return out
    bk, tk = b[known], t[known]
    bk = bk / np.maximum(bk.sum(axis=1, keepdims=True), 1e-300)
    b_true = bk[tk]  # one per row: the truth is one-hot
    where = (kind[known], age_bin[known])
    max_b = bk.max(axis=1)
    right = tk[np.arange(len(bk)), bk.argmax(axis=1)]
    np.add.at(out["contested"], where, 1.0)
    np.add.at(out["log_loss"], where, -np.log(np.maximum(b_true, PROB_CLIP)))
    np.add.at(out["brier"], where, np.sum(np.where(valid[known], (bk - tk) ** 2, 0.0), axis=1))
    np.add.at(out["truth_low"], where, (b_true < TRUTH_LOW).astype(float))
    np.add.at(out["favourite_wrong"], where, (~right).astype(float))
    rel = np.minimum(np.searchsorted(RELIABILITY_EDGES, max_b, side="right"), len(RELIABILITY_EDGES))
    np.add.at(out["reliability"], where + (rel, 0), 1.0)
    np.add.at(out["reliability"], where + (rel, 1), max_b)
    np.add.at(out["reliability"], where + (rel, 2), right.astype(float))
    return out


class CandidateAge:
    """Decisions since each agent's candidate set last changed, within one episode.

    An agent's age is 0 at the first decision that observes its current path
    version and grows by one per decision after it (also while it is out of
    sight).
    """

    def __init__(self):
        self._since: dict[int, tuple[int, int]] = {}

    def __call__(self, t: int, ids: np.ndarray, versions: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """(N,) ages at decision ``t`` of the agents ``ids`` (0 in empty slots)."""
        out = np.zeros(len(ids), dtype=np.int64)
        for k in np.flatnonzero(valid):
            aid, version = int(ids[k]), int(versions[k])
            seen = self._since.get(aid)
            if seen is None or seen[0] != version:
                seen = self._since[aid] = (version, t)
            out[k] = t - seen[1]
        return out


def _scores(sums: dict, reliability: np.ndarray) -> dict:
    """Rates from pooled sums (any sub-grid summed down to scalars) and the reliability bins (bins x 3)."""
    n = sums["contested"]
    d = max(n, 1.0)
    table = []
    for name, (count, max_b, correct) in zip(reliability_bin_names(), reliability):
        table.append(dict(bin=name, count=int(count), mean_max_b=max_b / count if count else None,
                          accuracy=correct / count if count else None))
    return dict(contested=int(n), truth_missing=int(sums["truth_missing"]),
                log_loss=sums["log_loss"] / d if n else None, brier=sums["brier"] / d if n else None,
                truth_below_0_01=sums["truth_low"] / d if n else None,
                favourite_wrong=sums["favourite_wrong"] / d if n else None, reliability=table)


@dataclass
class BeliefTally:
    """Pooled belief scores of one planner's episodes (sums and counts; add them to pool)."""

    planner: str
    episodes: int = 0
    steps: int = 0
    sums: dict = field(default_factory=lambda: {k: _grid() for k in SUM_KEYS})
    reliability: np.ndarray = field(
        default_factory=lambda: _grid((len(RELIABILITY_EDGES) + 1, len(RELIABILITY_KEYS))))

    def add(self, stats: dict) -> None:
        for k in SUM_KEYS:
            self.sums[k] = self.sums[k] + stats[k]
        self.reliability = self.reliability + stats["reliability"]

    def merge(self, other: "BeliefTally") -> None:
        self.add(dict(other.sums, reliability=other.reliability))
        self.episodes += other.episodes
        self.steps += other.steps

    def summary(self) -> dict:
        """Overall, ``by_type`` and ``by_age`` scores (see :func:`belief_stats` for the terms)."""
        def part(index):
            return _scores({k: float(v[index].sum()) for k, v in self.sums.items()},
                           self.reliability[index].reshape(-1, *self.reliability.shape[2:]).sum(axis=0))

        return dict(planner=self.planner, episodes=self.episodes, steps=self.steps,
                    **part((slice(None), slice(None))),
                    by_type={name: part((k, slice(None))) for k, name in TYPE_NAMES.items()},
                    by_age={name: part((slice(None), a)) for a, name in enumerate(age_bin_names())})


def belief_check(jobs, progress=None) -> dict[str, BeliefTally]:
    """Replay ``jobs`` (protocol jobs) and score every decision's belief against the truth, per planner."""
    from leader.evaluation.protocol import job_episode
    from leader.evaluation.truth import true_intentions

    out: dict[str, BeliefTally] = {}
    for job in jobs:
        tally = out.setdefault(job.planner, BeliefTally(job.planner))
        ep = job_episode(job, job.steps)
        ages = CandidateAge()
        while not ep.done:
            truth = true_intentions(ep)  # the state this step observes
            rec = ep.step()
            z = rec.obs
            valid = z.path_valid & z.exo_valid[:, None]
            if np.any(truth.astype(bool) & ~valid):
                raise RuntimeError(f"run {job.key}, decision {rec.t}: the truth is not aligned with the observation")
            age = ages(rec.t, z.exo_id, z.path_version, z.exo_valid)
            tally.add(belief_stats(rec.belief, truth, valid, z.exo_type, age))
        tally.episodes += 1
        tally.steps += len(ep.records)
        if progress is not None:
            progress(job)
    return out


def short_summary(summary: dict) -> dict:
    """One line of a planner's summary: the overall scores and each reliability bin's accuracy."""
    keys = ("planner", "episodes", "steps", "contested", "log_loss", "brier", "truth_below_0_01", "favourite_wrong")
    line = {k: summary[k] for k in keys}
    line["reliability"] = {r["bin"]: [r["count"], None if r["accuracy"] is None else round(r["accuracy"], 3)]
                           for r in summary["reliability"] if r["count"]}
    return line


def plot_reliability(summaries: list[dict], path: Path) -> Path:
    """Reliability diagrams (mean max b against accuracy, overall and per agent type), one panel per planner."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(summaries), figsize=(4.6 * len(summaries), 4.4), squeeze=False)
    for ax, s in zip(axes[0], summaries):
        ax.plot([0, 1], [0, 1], color="0.7", lw=1, ls="--", label="calibrated")
        for name, part, style in [("all", s, "k-o")] + [(n, s["by_type"][n], "-.") for n in TYPE_NAMES.values()]:
            rows = [r for r in part["reliability"] if r["count"]]
            if rows:
                ax.plot([r["mean_max_b"] for r in rows], [r["accuracy"] for r in rows], style,
                        label=f"{name} ({part['contested']})", ms=4)
        ax.set(xlim=(0, 1.02), ylim=(0, 1.02), xlabel="max b (bin mean)", ylabel="favourite right",
               title=f"{s['planner']}: log-loss {s['log_loss'] or 0:.3f}, Brier {s['brier'] or 0:.3f}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
