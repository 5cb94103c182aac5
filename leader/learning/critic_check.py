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

The gate against its own ceiling. Each held-out q is planned ``R`` times and
the check reads the mean, so even a critic that knew every expected
q-difference would not correlate 1 with those means: the search's noise left
in a mean of R caps it. With the per-pair variance of one search's difference
(``diff_var``, over the R replans) the check estimates that cap,
``ceiling = sqrt(signal / (signal + noise / R))`` (signal: the variance of the
mean differences less that noise; :func:`leader.evaluation.diagnostics.difference_ceiling`
measures the same on a run's decisions). A gate with ``ceiling_share`` asks
for that share of the ceiling instead of a fixed correlation, and fails where
the ceiling itself is under ``min_ceiling`` (the held-out differences are then
mostly noise: nothing a critic could learn). With ``dead_band``, pairs whose
planner difference lies within that many standard errors of zero count in no
sign share (their sign is the search's noise).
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
        ceiling_share: above 0: the least correlation is this share of the check's ceiling (where
            the held-out rows give one: two or more replans), instead of ``min_correlation``.
        min_ceiling: with ``ceiling_share``, a ceiling under this fails the check.
        dead_band: pairs whose planner difference is within this many standard errors (of a mean
            of R searches) of zero count in no sign share (0: only exact zeros are left out).
        min_z: the correlation must also lie this many standard errors above zero (Fisher's
            z, atanh(corr) sqrt(pairs - 3)): a share of a low ceiling is no pass where the pairs
            cannot tell it from none (0: no such test).
    """

    min_correlation: float = 0.5
    min_sign: float = 0.75
    min_groups: int = 20
    ceiling_share: float = 0.0
    min_ceiling: float = 0.2
    dead_band: float = 0.0
    min_z: float = 0.0

    def __post_init__(self):
        if not self.min_z >= 0.0:
            raise ValueError(f"min_z must be non-negative, not {self.min_z}")
        if not 0.0 <= self.ceiling_share <= 1.0:
            raise ValueError(f"ceiling_share must lie in [0, 1], not {self.ceiling_share}")
        if not 0.0 <= self.min_ceiling <= 1.0:
            raise ValueError(f"min_ceiling must lie in [0, 1], not {self.min_ceiling}")
        if not self.dead_band >= 0.0:
            raise ValueError(f"dead_band must be non-negative, not {self.dead_band}")
        if not -1.0 <= self.min_correlation <= 1.0:
            raise ValueError(f"min_correlation must lie in [-1, 1], not {self.min_correlation}")
        if not 0.0 <= self.min_sign <= 1.0:
            raise ValueError(f"min_sign must lie in [0, 1], not {self.min_sign}")
        if self.min_groups < 1:
            raise ValueError("min_groups must be at least 1")


def _pairs(group: np.ndarray, real: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Each alternative row whose group has its real row, that real row, and how many such groups."""
    ids, first = np.unique(group[real], return_index=True)
    if len(ids) != int(real.sum()):
        raise ValueError("a held-out group has more than one real row")
    real_rows = np.flatnonzero(real)[first]
    alt = np.flatnonzero(~real & np.isin(group, ids))
    at = real_rows[np.searchsorted(ids, group[alt])]
    return alt, at, len(np.unique(group[alt]))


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
    alt, at, groups = _pairs(group, real)
    return critic[alt] - critic[at], planner[alt] - planner[at], groups


def ceiling(planner_diff: np.ndarray, diff_var: np.ndarray, replans: int) -> dict:
    """The best correlation any critic could reach with these mean differences (module docstring).

    ``diff_var``: (P,) each pair's variance of one search's difference over its ``replans`` searches
    (ddof 1). Returns ``ceiling`` (None with fewer than two replans or three pairs, or no spread)
    and ``noise_se``, the standard error of one mean difference (None likewise).
    """
    dp, dv = np.asarray(planner_diff, np.float64), np.asarray(diff_var, np.float64)
    if replans < 2 or len(dp) < 3 or not np.isfinite(dv).all():
        return dict(ceiling=None, noise_se=None)
    noise = float(dv.mean()) / replans
    signal = max(float(dp.var(ddof=1)) - noise, 0.0)
    return dict(ceiling=float(np.sqrt(signal / (signal + noise))) if signal + noise > 0 else None,
                noise_se=float(np.sqrt(noise)))


def summarise(critic_diff: np.ndarray, planner_diff: np.ndarray, groups: int, dead_zone: float = 0.0) -> dict:
    """Correlation and sign agreement of the differences.

    Pairs whose planner difference is within ``dead_zone`` of zero (exactly zero by default: the
    alternative planned the same scenarios) have no sign to get right and count in neither share.
    ``corr`` is None with fewer than three pairs or no spread.
    """
    dc, dp = np.asarray(critic_diff, np.float64), np.asarray(planner_diff, np.float64)
    corr = (float(np.corrcoef(dc, dp)[0, 1]) if len(dc) > 2 and np.std(dc) > 0 and np.std(dp) > 0 else None)
    signed = np.abs(dp) > dead_zone
    sign = float(np.mean(np.sign(dc[signed]) == np.sign(dp[signed]))) if signed.any() else None
    return dict(groups=int(groups), pairs=int(len(dc)), corr=corr, sign=sign, signed_pairs=int(signed.sum()))


def check(critic: np.ndarray, planner: np.ndarray, group: np.ndarray, real: np.ndarray,
          diff_var: np.ndarray | None = None, replans: int = 1, dead_band: float = 0.0) -> dict:
    """The check over held-out rows (what the trainer calls): groups, pairs, corr, sign, signed_pairs,
    and, with ``diff_var`` (R,: each alternative row's variance of one search's difference from its
    group's real row, over ``replans`` searches), ``ceiling`` and ``noise_se`` (:func:`ceiling`);
    pairs within ``dead_band`` of those standard errors of zero count in no sign share."""
    dc, dp, groups = group_differences(critic, planner, group, real)
    cap = dict(ceiling=None, noise_se=None)
    if diff_var is not None:
        alt, _, _ = _pairs(np.asarray(group), np.asarray(real, bool))
        cap = ceiling(dp, np.asarray(diff_var, np.float64)[alt], replans)
    zone = dead_band * cap["noise_se"] if cap["noise_se"] is not None else 0.0
    return {**summarise(dc, dp, groups, zone), **cap}


def needed_correlation(result: dict, gate: GateConfig) -> float | None:
    """The least correlation ``gate`` asks of a :func:`check` result: a share of its ceiling, or the
    fixed one; None where the ceiling is asked for and is under ``min_ceiling`` (no pass)."""
    if gate.ceiling_share > 0 and result.get("ceiling") is not None:
        return gate.ceiling_share * result["ceiling"] if result["ceiling"] >= gate.min_ceiling else None
    return gate.min_correlation


def passes(result: dict, gate: GateConfig) -> bool:
    """Whether a :func:`check` result opens the gate."""
    needed = needed_correlation(result, gate)
    if result["corr"] is None or result["sign"] is None or needed is None or result["groups"] < gate.min_groups:
        return False
    z = float(np.arctanh(min(result["corr"], 1.0 - 1e-12))) * np.sqrt(max(result["pairs"] - 3, 1))
    return bool(result["corr"] >= needed and result["sign"] >= gate.min_sign and z >= gate.min_z)
