"""The critic check on held-out decisions, and the gate it opens for the generator.

A held-out group is one decision the actor planned under its real q and again
under a few alternative q's from the same (b, z) and the same random stream
(:mod:`leader.learning.actors`). No update ever samples it. Per group and
alternative, the planner's difference is V-hat(q_alt) - V-hat(q_real) and the
critic's is C(b, z, q_alt) - C(b, z, q_real), both in V-hat's units. The check
asks whether the second follows the first: their correlation over all pairs,
and the share of pairs whose signs agree. A generator that minimises a critic
failing this check learns nothing about the planner, so the generator may be
made to wait for it (issue 12's gate: correlation >= 0.5, sign right >= 75 %).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GateConfig:
    """When the critic counts as trustworthy.

    Attributes:
        min_correlation: least correlation between the critic's and the planner's q-differences.
        min_sign: least share of pairs whose differences have the same sign [0, 1].
        min_groups: fewer held-out groups than this give no verdict (the check fails).
    """

    min_correlation: float = 0.5
    min_sign: float = 0.75
    min_groups: int = 20

    def __post_init__(self):
        if not -1.0 <= self.min_correlation <= 1.0:
            raise ValueError(f"min_correlation must lie in [-1, 1], not {self.min_correlation}")
        if not 0.0 <= self.min_sign <= 1.0:
            raise ValueError(f"min_sign must lie in [0, 1], not {self.min_sign}")
        if self.min_groups < 1:
            raise ValueError("min_groups must be at least 1")


def group_differences(critic: np.ndarray, planner: np.ndarray, group: np.ndarray, real: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, int]:
    """Alternative minus real, per group, for the critic and the planner.

    Args:
        critic: (R,) the critic's value of each row [V-hat's units].
        planner: (R,) the planner's V-hat of each row.
        group: (R,) int, the decision each row belongs to.
        real: (R,) bool, the row of its group's real plan (one per group).

    Returns:
        (P,) critic differences, (P,) planner differences (one per alternative
        row whose group has its real row), and the number of such groups.
    """
    critic, planner = np.asarray(critic, np.float64), np.asarray(planner, np.float64)
    group, real = np.asarray(group), np.asarray(real, bool)
    if not (critic.shape == planner.shape == group.shape == real.shape and critic.ndim == 1):
        raise ValueError(f"critic, planner, group and real must be 1-D of one length, not {critic.shape}, "
                         f"{planner.shape}, {group.shape}, {real.shape}")
    ids, first = np.unique(group[real], return_index=True)
    if len(ids) != int(real.sum()):
        raise ValueError("a held-out group has more than one real row")
    real_rows = np.flatnonzero(real)[first]
    alt = ~real & np.isin(group, ids)
    at = real_rows[np.searchsorted(ids, group[alt])]
    groups = len(np.unique(group[alt]))
    return critic[alt] - critic[at], planner[alt] - planner[at], groups


def summarise(critic_diff: np.ndarray, planner_diff: np.ndarray, groups: int) -> dict:
    """Correlation and sign agreement of the differences.

    Pairs whose planner difference is exactly zero (the alternative planned
    the same scenarios) have no sign to get right and count in neither share.
    ``corr`` is None with fewer than three pairs or no spread.
    """
    dc, dp = np.asarray(critic_diff, np.float64), np.asarray(planner_diff, np.float64)
    corr = (float(np.corrcoef(dc, dp)[0, 1]) if len(dc) > 2 and np.std(dc) > 0 and np.std(dp) > 0 else None)
    signed = dp != 0
    sign = float(np.mean(np.sign(dc[signed]) == np.sign(dp[signed]))) if signed.any() else None
    return dict(groups=int(groups), pairs=int(len(dc)), corr=corr, sign=sign)


def check(critic: np.ndarray, planner: np.ndarray, group: np.ndarray, real: np.ndarray) -> dict:
    """The check over held-out rows (what the trainer calls): groups, pairs, corr, sign."""
    return summarise(*group_differences(critic, planner, group, real))


def passes(result: dict, gate: GateConfig) -> bool:
    """Whether a :func:`check` result opens the gate."""
    return (result["groups"] >= gate.min_groups and result["corr"] is not None and result["sign"] is not None
            and result["corr"] >= gate.min_correlation and result["sign"] >= gate.min_sign)
