"""Importance sampling of start states: draw from a proposal q, weigh by p/q.

IS-DESPOT (Luo et al., IJRR 2019) samples a scenario's start state from a
proposal q over the hidden state instead of the belief p, and weighs it by
p(s0) / q(s0), normalised over the K scenarios. The planner only sees the
states and the weights; how they are drawn is the model's and belief's
business. This module holds the common case: hidden state made of independent
discrete variables (one intention per exo-agent, one quality per rock), where
p and q are products of per-variable distributions and the weight is the
product of per-variable ratios.
"""

from __future__ import annotations

import numpy as np


def normalised_weights(log_ratio: np.ndarray) -> np.ndarray:
    """(K,) weights proportional to exp(log_ratio), summing to one.

    Subtracting the maximum first keeps the exponentials finite for products
    over many variables.
    """
    log_ratio = np.asarray(log_ratio, dtype=np.float64)
    if log_ratio.ndim != 1 or log_ratio.size == 0:
        raise ValueError(f"log_ratio must be a non-empty vector, got shape {log_ratio.shape}")
    top = log_ratio.max()
    if not np.isfinite(top):
        raise ValueError("no sample has a positive, finite weight")
    w = np.exp(log_ratio - top)
    return w / w.sum()


def check_distributions(p: np.ndarray, name: str = "p") -> np.ndarray:
    """``p`` as a (num_vars, num_values) float64 array whose rows are distributions.

    Variables with fewer values pad their rows with zeros.
    """
    p = np.asarray(p, dtype=np.float64)
    if p.ndim != 2 or p.shape[0] == 0 or p.shape[1] == 0:
        raise ValueError(f"{name} must be (num_vars, num_values), got shape {p.shape}")
    if not np.all(np.isfinite(p)) or np.any(p < 0.0):
        raise ValueError(f"{name} must be finite and non-negative")
    if not np.allclose(p.sum(axis=1), 1.0, atol=1e-9):
        raise ValueError(f"every row of {name} must sum to one, got {p.sum(axis=1)}")
    return p


def sample_independent(
    p: np.ndarray,
    num_samples: int,
    rng: np.random.Generator,
    q: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Draw joint values of independent discrete variables from q, weighted p/q.

    Args:
        p: (num_vars, num_values) belief, one distribution per row.
        num_samples: K.
        rng: the generator to draw with.
        q: (num_vars, num_values) proposal, or None for q = p (all weights 1/K).
            q must be positive wherever p is, or the estimate would be biased.

    Returns:
        values: (K, num_vars) int64, values[k, v] in [0, num_values).
        weights: (K,) float64, prod_v p[v, x] / q[v, x], normalised to sum to one.
    """
    p = check_distributions(p, "p")
    q = p if q is None else check_distributions(q, "q")
    if q.shape != p.shape:
        raise ValueError(f"q must have the shape of p {p.shape}, got {q.shape}")
    if np.any((p > 0.0) & (q <= 0.0)):
        raise ValueError("q must be positive wherever p is")
    if num_samples < 1:
        raise ValueError("num_samples must be at least 1")
    cdf = np.cumsum(q, axis=1)
    u = rng.random((num_samples, p.shape[0]))
    values = np.empty((num_samples, p.shape[0]), np.int64)
    for v in range(p.shape[0]):
        # Rounding must never push a draw past the last value q allows; values
        # of zero probability take no room in the cdf and are never drawn.
        last = np.flatnonzero(q[v] > 0.0)[-1]
        cdf[v, last:] = np.inf
        values[:, v] = np.searchsorted(cdf[v], u[:, v], side="right")
    rows = np.arange(p.shape[0])
    with np.errstate(divide="ignore"):
        log_ratio = (np.log(p[rows, values]) - np.log(q[rows, values])).sum(axis=1)
    return values, normalised_weights(log_ratio)


def ess_share(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Effective sample size of importance sampling from q for p, as a share of the samples, per variable.

    ``1 / sum_x p(x)^2 / q(x)`` (Kish's ESS over K, for K large): 1 when q = p,
    small when q puts its mass where p has little. p's rows are normalised
    first; entries where both are zero (invalid values) count for nothing.

    Args:
        p: (..., num_values) target weights (non-negative).
        q: (..., num_values) proposal.

    Returns:
        (...,) shares in (0, 1] (a variable with q = 0 where p > 0 gets a share near 0).
    """
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    pn = p / np.maximum(p.sum(axis=-1, keepdims=True), 1e-300)
    second = (pn * pn / np.maximum(q, 1e-300)).sum(axis=-1)
    return 1.0 / np.maximum(second, 1e-300)
