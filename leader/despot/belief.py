"""Beliefs: what a planner samples its scenarios from, and how they update.

A belief answers two questions: :meth:`Belief.sample` draws K start states
(rows for the model) with their normalised importance weights, from the
belief itself or from a proposal; :meth:`Belief.update` returns the belief
after an action and the observation it produced. The benchmark problems keep
exact beliefs (their hidden state is small and discrete); :class:`ParticleBelief`
is the model-agnostic fallback that needs nothing but the model's ``step``.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from leader.despot.importance import normalised_weights
from leader.despot.model import Model


class Belief(Protocol):
    """What the episode loop and the planner need from a belief."""

    def sample(
        self, num: int, rng: np.random.Generator, proposal: object | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(num, state_dim) start states and (num,) weights summing to one."""
        ...

    def update(self, action: int, obs: int) -> Belief:
        """The belief after ``action`` was taken and ``obs`` seen."""
        ...


class ParticleBelief:
    """Weighted particles, updated by simulation and rejection.

    ``update`` moves resampled particles through the model's ``step`` with
    fresh random numbers and keeps those whose simulated observation equals the
    real one (and that did not terminate), until it has ``num_particles`` of
    them or ``max_rounds`` rounds have passed. That is exact in the limit for
    discrete observations, with no observation model needed.

    Args:
        model: the model whose ``step`` moves the particles.
        particles: (N, state_dim) states.
        weights: (N,) non-negative weights, or None for uniform.
        rng: generator for resampling and the simulated steps.
    """

    def __init__(
        self,
        model: Model,
        particles: np.ndarray,
        rng: np.random.Generator,
        weights: np.ndarray | None = None,
        max_rounds: int = 20,
    ) -> None:
        particles = np.ascontiguousarray(particles, dtype=np.float64)
        if particles.ndim != 2 or particles.shape[1] != model.state_dim or len(particles) == 0:
            raise ValueError(f"particles must be (N, {model.state_dim}), got {particles.shape}")
        if weights is None:
            weights = np.full(len(particles), 1.0 / len(particles))
        weights = np.asarray(weights, dtype=np.float64)
        if weights.shape != (len(particles),) or np.any(weights < 0.0) or weights.sum() <= 0.0:
            raise ValueError("weights must be (N,), non-negative, with a positive sum")
        self.model = model
        self.particles = particles
        self.weights = weights / weights.sum()
        self.rng = rng
        self.max_rounds = max_rounds

    def sample(
        self, num: int, rng: np.random.Generator, proposal: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Draw ``num`` particles from the proposal over particles.

        Args:
            proposal: (N,) probabilities q over the particles, or None to draw
                from the belief's own weights p; the weights returned are p/q,
                normalised.
        """
        p = self.weights
        q = p if proposal is None else np.asarray(proposal, dtype=np.float64)
        if q.shape != p.shape or np.any(q < 0.0) or not np.isclose(q.sum(), 1.0):
            raise ValueError("proposal must be (N,) probabilities summing to one")
        if np.any((p > 0.0) & (q <= 0.0)):
            raise ValueError("proposal must be positive wherever the belief is")
        idx = rng.choice(len(p), size=num, p=q)
        with np.errstate(divide="ignore"):
            log_ratio = np.log(p[idx]) - np.log(q[idx])
        return self.particles[idx].copy(), normalised_weights(log_ratio)

    def update(self, action: int, obs: int) -> ParticleBelief:
        """Particles consistent with ``obs`` after ``action``, uniformly weighted.

        Raises:
            RuntimeError: where no simulated particle reproduced the observation.
        """
        n = len(self.particles)
        step = self.model.step
        data = self.model.data
        kept: list[np.ndarray] = []
        count = 0
        for _ in range(self.max_rounds):
            idx = self.rng.choice(n, size=n, p=self.weights)
            states = self.particles[idx].copy()
            rand = self.rng.random(n)
            for i in range(n):
                _, o, terminal = step(states[i], action, rand[i], data)
                if o == obs and not terminal:
                    kept.append(states[i])
                    count += 1
            if count >= n:
                break
        if count == 0:
            raise RuntimeError(
                f"particle belief of {self.model.name!r}: no particle reproduced "
                f"observation {obs} after action {action}"
            )
        return ParticleBelief(self.model, np.array(kept[:n]), self.rng, None, self.max_rounds)
