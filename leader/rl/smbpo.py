"""SMBPO: safe model-based policy optimisation (Thomas, Luo and Ma, NeurIPS 2021, "Safe Reinforcement
Learning by Imagining the Near Future"), in torch, on Stable-Baselines3's SAC.

The method:

- An ensemble of ``E`` probabilistic dynamics models (:class:`DynamicsEnsemble`): each member maps
  (observation, action) to a Gaussian over the next observation's change and the reward (mean and
  log-variance, the log-variance bounded softly between learned limits as in PETS and MBPO), trained
  by Gaussian negative log-likelihood, each member on its own bootstrap draw of the real replay.
- An unsafe-state indicator: here *learned* (:class:`UnsafeClassifier`), a classifier of the next
  observation trained on the real replay, labelled by the environment's ``info["collisions"]``. The
  observation carries the agents' relative positions and sizes, but a known rule would have to
  redo the simulator's oriented-box test from clipped, scaled features, so it is learned.
- Imagined rollouts (:func:`imagine`) of horizon ``H`` from states of the real replay, each step from
  a member drawn at random per state; a rollout stops at the first predicted unsafe state.
- A collision is the unsafe state, and it absorbs: its value is ``-C / (1 - gamma)`` with, by
  default, ``C = (r_max - r_min) / gamma^H - r_max`` (:func:`penalty`), ``r_max`` and ``r_min`` the
  largest and smallest reward of the *safe* real transitions seen so far (the paper's bounds are those of
  the task's reward; this environment's reward also charges collisions, which the absorbing value
  replaces, so the collision steps are left out of the range). That C is the paper's bound, the form
  used here: with an unsafe state reached at step t <= H, the trajectory is worth at most
  ``r_max (1 - gamma^t) / (1 - gamma) - gamma^t C / (1 - gamma)``, a safe one at least
  ``r_min / (1 - gamma)``, and the first is the lower for every t <= H exactly when
  ``C > (r_max - r_min) / gamma^H - r_max`` (Thomas et al. 2021, section 4, the condition of their
  Theorem 1 on the H-step-irrecoverable states). It is the lowest C with that guarantee; here C is set
  to it (``SMBPOConfig.penalty_c = 0``) or to a fixed value (``penalty_c > 0``), and the logs give both.
  With this environment's safe rewards in [-1.1, 0] (the speed term and the action cost), gamma = 0.99
  and H = 10, the bound is 1.1 / 0.99^10 = 1.217, an absorbing value of -121.7 against the -100 of
  standing still for ever. A transition into an unsafe state has
  the target ``r + gamma * (-C / (1 - gamma))`` (:func:`absorbing_target`), on real and imagined data
  alike (the real episode drives on after a collision, as the planners' do, but for the critic the
  collision ends it).
- SAC on a mix of real and imagined transitions: a share ``real_ratio`` of every batch from the real
  replay, the rest from the imagined one. SAC is Stable-Baselines3's: its actor, twin critics, target
  critics, entropy coefficient and their optimisers; only :meth:`SMBPO.train` is rewritten, for the
  mixed batch and the absorbing target (its losses are SB3's).

The paper's settings (its official code's defaults) and where this module deviates, for the CPU
budget of a 2-core machine and a 1,090-value observation:

=========================  ===========================  ===================================================
setting                    paper                        here (default)
=========================  ===========================  ===================================================
horizon H                  10                           10
ensemble size              7 (5 elites, as MBPO)        5, all used (no elite selection)
real ratio                 0.1                          0.1
model training             every 250 env steps, 2,000   every 250 env steps, 200 gradient steps
                           gradient steps (10,000 at    (``model_updates``)
                           the first fit)
rollouts                   100 start states per step    32 start states per vector step
                                                        (``rollout_batch``)
SAC updates per env step   10                           ``updates_per_step`` of ``leader train-rl`` (1)
model width                200 x 4 hidden layers        200 x 2 (``model_hidden``)
unsafe indicator           known (the benchmark's)      learned from real collisions (see above)
=========================  ===========================  ===================================================

The imagined replay is not saved in checkpoints: a resumed run fills it again from its restored models
before its first update.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F
from stable_baselines3 import SAC
from stable_baselines3.common.utils import polyak_update
from torch import nn

from leader.rl import esac
from leader.rl.esac import ESACPolicy


@dataclass(frozen=True)
class SMBPOConfig:
    """SMBPO's settings beyond SAC's (the module docstring compares them with the paper's).

    Attributes:
        horizon: imagined rollout length H [decisions].
        ensemble_size: dynamics models in the ensemble (E).
        real_ratio: share of real transitions in every SAC batch, in [0, 1].
        model_period: environment steps between two fits of the models (the first fit comes with the
            first SAC update).
        model_updates: gradient steps of each fit, for the dynamics and for the unsafe classifier.
        model_batch: samples per model gradient step (per member).
        model_hidden: width of the models' two hidden layers.
        model_lr: Adam learning rate of the models.
        rollout_batch: start states of imagined rollouts per training call (per vector step).
        imagined_capacity: transitions the imagined replay holds (the newest).
        unsafe_threshold: a predicted unsafe probability at or above this counts as a collision.
        penalty_c: the collision penalty C [reward units per step]; 0: the paper's bound from the reward
            range seen so far (:func:`penalty`, the module docstring).
    """

    horizon: int = 10
    ensemble_size: int = 5
    real_ratio: float = 0.1
    model_period: int = 250
    model_updates: int = 200
    model_batch: int = 256
    model_hidden: int = 200
    model_lr: float = 1e-3
    rollout_batch: int = 32
    imagined_capacity: int = 10_000
    unsafe_threshold: float = 0.5
    penalty_c: float = 0.0

    def __post_init__(self):
        for name in ("horizon", "ensemble_size", "model_period", "model_updates", "model_batch", "model_hidden",
                     "rollout_batch", "imagined_capacity"):
            if getattr(self, name) < 1:
                raise ValueError(f"SMBPOConfig.{name} must be at least 1, not {getattr(self, name)!r}")
        if not 0.0 <= self.real_ratio <= 1.0:
            raise ValueError(f"SMBPOConfig.real_ratio must be in [0, 1], not {self.real_ratio!r}")
        if not (self.model_lr > 0 and 0.0 < self.unsafe_threshold < 1.0):
            raise ValueError("SMBPOConfig: model_lr must be positive and unsafe_threshold in (0, 1)")
        if not self.penalty_c >= 0.0:
            raise ValueError(f"SMBPOConfig.penalty_c must be non-negative (0: the bound), not {self.penalty_c!r}")


# ---------------------------------------------------------------------- the absorbing unsafe state
def penalty(r_max: float, r_min: float, gamma: float, horizon: int) -> float:
    """SMBPO's collision penalty C = (r_max - r_min) / gamma^H - r_max [reward units].

    With it, any trajectory that reaches an unsafe state within H steps is worth less than any that
    does not (the paper's Theorem 1), whatever the rewards in between.

    Raises:
        ValueError: ``r_min > r_max``, gamma outside (0, 1), or H < 1.
    """
    if not r_min <= r_max:
        raise ValueError(f"penalty: r_min {r_min!r} is above r_max {r_max!r}")
    if not 0.0 < gamma < 1.0 or horizon < 1:
        raise ValueError(f"penalty: gamma must be in (0, 1) and the horizon at least 1, not {gamma!r}, {horizon!r}")
    return (r_max - r_min) / gamma**horizon - r_max


def unsafe_value(c: float, gamma: float) -> float:
    """The value of the absorbing unsafe state, -C / (1 - gamma): the penalty C every step for ever."""
    return -c / (1.0 - gamma)


def absorbing_target(rewards: torch.Tensor, next_values: torch.Tensor, dones: torch.Tensor,
                     unsafe: torch.Tensor, gamma: float, value_unsafe: float) -> torch.Tensor:
    """The critic's target of transitions (B, 1) each: the TD target, or, into an unsafe state, the absorbing one.

    Args:
        rewards: (B, 1) the transitions' rewards.
        next_values: (B, 1) the soft value of the next state (SAC: min of the target critics minus the
            entropy term).
        dones: (B, 1) 1 where the episode ended at the goal (no bootstrap), else 0.
        unsafe: (B, 1) 1 where the next state is unsafe (a collision), else 0.
        gamma: the discount.
        value_unsafe: :func:`unsafe_value`.

    Returns:
        (B, 1) ``r + gamma * (1 - done) * V(s')``, and ``r + gamma * value_unsafe`` where unsafe.
    """
    safe = rewards + gamma * (1.0 - dones) * next_values
    return torch.where(unsafe > 0.5, rewards + gamma * value_unsafe, safe)


# ---------------------------------------------------------------------- the models
class _EnsembleLinear(nn.Module):
    """E independent linear layers applied to (E, B, in) at once."""

    def __init__(self, num_members: int, num_in: int, num_out: int):
        super().__init__()
        bound = 1.0 / math.sqrt(num_in)
        self.weight = nn.Parameter(torch.empty(num_members, num_in, num_out).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.zeros(num_members, 1, num_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


STATISTICS_SAMPLE = 10_000
"""Transitions the standardisation statistics are taken from (a random subset of a larger replay)."""


class DynamicsEnsemble(nn.Module):
    """E probabilistic models of (observation, action) -> Gaussian over (next observation - observation, reward).

    Inputs and targets are standardised with the statistics of the data of the last :meth:`fit`
    (buffers, saved with the weights). The log-variance is bounded softly between learned limits
    (``max_logvar``, ``min_logvar``; PETS, Chua et al. 2018), with a small penalty that keeps the
    limits tight.

    Args:
        obs_dim: D, observation length.
        action_dim: A, action length.
        num_members: E.
        hidden: width of the two hidden layers.
    """

    def __init__(self, obs_dim: int, action_dim: int, num_members: int = 5, hidden: int = 200):
        super().__init__()
        self.obs_dim, self.action_dim, self.num_members = int(obs_dim), int(action_dim), int(num_members)
        num_in, num_out = obs_dim + action_dim, obs_dim + 1
        self.layers = nn.ModuleList([_EnsembleLinear(num_members, num_in, hidden),
                                     _EnsembleLinear(num_members, hidden, hidden),
                                     _EnsembleLinear(num_members, hidden, 2 * num_out)])
        self.max_logvar = nn.Parameter(torch.full((1, 1, num_out), 0.5))
        self.min_logvar = nn.Parameter(torch.full((1, 1, num_out), -10.0))
        for name, size in (("in_mean", num_in), ("in_std", num_in), ("out_mean", num_out), ("out_std", num_out)):
            self.register_buffer(name, torch.zeros(size) if "mean" in name else torch.ones(size))

    def _raw(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Standardised mean and bounded log-variance (E, B, D + 1) from standardised inputs (E, B, D + A)."""
        for layer in self.layers[:-1]:
            x = F.silu(layer(x))
        mean, logvar = self.layers[-1](x).chunk(2, dim=-1)
        logvar = self.max_logvar - F.softplus(self.max_logvar - logvar)
        logvar = self.min_logvar + F.softplus(logvar - self.min_logvar)
        return mean, logvar

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Every member's prediction, in the data's units.

        Args:
            obs: (B, D) or (E, B, D) observations.
            actions: (B, A) or (E, B, A) actions (scaled to [-1, 1]).

        Returns:
            mean (E, B, D + 1) and log-variance (E, B, D + 1) of (next obs - obs, reward).
        """
        x = torch.cat([obs, actions], dim=-1)
        if x.dim() == 2:
            x = x.expand(self.num_members, *x.shape)
        mean, logvar = self._raw((x - self.in_mean) / self.in_std)
        return mean * self.out_std + self.out_mean, logvar + 2.0 * torch.log(self.out_std)

    def nll(self, obs: torch.Tensor, actions: torch.Tensor, next_obs: torch.Tensor,
            rewards: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The training loss and the Gaussian NLL per target value [nats], on standardised targets.

        Args: (E, B, D), (E, B, A), (E, B, D), (E, B, 1): each member's own batch.
        """
        x = (torch.cat([obs, actions], dim=-1) - self.in_mean) / self.in_std
        target = (torch.cat([next_obs - obs, rewards], dim=-1) - self.out_mean) / self.out_std
        mean, logvar = self._raw(x)
        per_value = 0.5 * ((mean - target) ** 2 * torch.exp(-logvar) + logvar + math.log(2.0 * math.pi))
        nll = per_value.mean()
        loss = nll + 0.01 * (self.max_logvar.sum() - self.min_logvar.sum()) / self.max_logvar.numel()
        return loss, nll.detach()

    def set_statistics(self, obs: np.ndarray, actions: np.ndarray, next_obs: np.ndarray,
                       rewards: np.ndarray) -> None:
        """Standardise with the mean and standard deviation of this data (constant columns keep std 1)."""
        def stats(a):
            a = torch.as_tensor(a, dtype=torch.float32)
            std = a.std(dim=0) if len(a) > 1 else torch.ones(a.shape[1])
            return a.mean(dim=0), torch.where(std < 1e-6, torch.ones_like(std), std)

        self.in_mean[:], self.in_std[:] = stats(np.concatenate([obs, actions], axis=1))
        self.out_mean[:], self.out_std[:] = stats(np.concatenate([next_obs - obs, rewards], axis=1))

    def fit(self, data: tuple[np.ndarray, ...], updates: int, batch: int, optimizer: torch.optim.Optimizer,
            rng: np.random.Generator) -> list[float]:
        """``updates`` Adam steps on bootstrap batches (each member its own draw); the NLL of each step.

        Args:
            data: obs (T, D), actions (T, A), next obs (T, D), rewards (T, 1), float32.
            updates, batch: gradient steps and samples per member per step.
            optimizer: over this module's parameters.
            rng: draws the batches.
        """
        obs, actions, next_obs, rewards = (torch.as_tensor(a, dtype=torch.float32) for a in data)
        some = np.sort(rng.choice(len(obs), size=min(len(obs), STATISTICS_SAMPLE), replace=False))
        self.set_statistics(*(a[some] for a in data))
        losses = []
        for _ in range(updates):
            idx = torch.as_tensor(rng.integers(len(obs), size=(self.num_members, batch)))
            loss, nll = self.nll(obs[idx], actions[idx], next_obs[idx], rewards[idx])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            losses.append(float(nll))
        return losses

    @torch.no_grad()
    def sample(self, obs: torch.Tensor, actions: torch.Tensor, members: torch.Tensor,
               generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """One imagined step: each state's next observation and reward drawn from its member's Gaussian.

        Args:
            obs: (B, D); actions: (B, A); members: (B,) int64 member of each state.
            generator: the draws' generator.

        Returns:
            next obs (B, D) and rewards (B,).
        """
        mean, logvar = self(obs, actions)
        rows = torch.arange(len(obs))
        mean, std = mean[members, rows], torch.exp(0.5 * logvar[members, rows])
        draw = mean + std * torch.randn(mean.shape, generator=generator)
        return obs + draw[:, :-1], draw[:, -1]


class UnsafeClassifier(nn.Module):
    """P(the observation is of an unsafe state: a collision happened in the step that led to it)."""

    def __init__(self, obs_dim: int, hidden: int = 200):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(obs_dim, hidden), nn.SiLU(), nn.Linear(hidden, hidden), nn.SiLU(),
                                 nn.Linear(hidden, 1))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """(B,) logits."""
        return self.net(obs).squeeze(-1)

    def fit(self, next_obs: np.ndarray, unsafe: np.ndarray, updates: int, batch: int,
            optimizer: torch.optim.Optimizer, rng: np.random.Generator) -> list[float]:
        """Binary cross-entropy steps, the rare unsafe class weighted up to balance; the loss of each step."""
        x = torch.as_tensor(next_obs, dtype=torch.float32)
        y = torch.as_tensor(unsafe, dtype=torch.float32)
        positives = float(y.sum())
        weight = torch.tensor(min(max((len(y) - positives) / positives, 1.0), 100.0) if positives else 1.0)
        losses = []
        for _ in range(updates):
            idx = torch.as_tensor(rng.integers(len(x), size=batch))
            loss = F.binary_cross_entropy_with_logits(self(x[idx]), y[idx], pos_weight=weight)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            losses.append(float(loss.detach()))
        return losses


def classifier_rates(predicted: np.ndarray, unsafe: np.ndarray) -> dict:
    """How a collision classifier's calls compare with what happened on real transitions.

    Args:
        predicted: (T,) bool, the classifier said unsafe.
        unsafe: (T,) bool, a collision happened.

    Returns:
        ``false_positive_rate`` (predicted a collision where none happened, per safe transition),
        ``true_positive_rate`` (per collision), ``predicted_share`` (of all) and ``collision_share`` (of
        all); a rate is None where its class is empty.
    """
    predicted, unsafe = np.asarray(predicted, dtype=bool), np.asarray(unsafe, dtype=bool)
    safe = ~unsafe
    return dict(false_positive_rate=float((predicted & safe).sum() / safe.sum()) if safe.any() else None,
                true_positive_rate=float((predicted & unsafe).sum() / unsafe.sum()) if unsafe.any() else None,
                predicted_share=float(predicted.mean()) if len(predicted) else None,
                collision_share=float(unsafe.mean()) if len(unsafe) else None)


# ---------------------------------------------------------------------- imagined rollouts
@dataclass(frozen=True)
class Imagined:
    """Transitions of imagined rollouts, (T, ...) each: obs, actions, rewards, next_obs, unsafe (bool)."""

    obs: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    next_obs: torch.Tensor
    unsafe: torch.Tensor


def imagine(start_obs: torch.Tensor, horizon: int, act: Callable, step: Callable, is_unsafe: Callable,
            num_members: int, generator: torch.Generator | None = None) -> Imagined:
    """Roll out from ``start_obs`` for ``horizon`` steps, each state's step from a member drawn afresh.

    A rollout stops at the first unsafe state: that transition is kept (marked unsafe, it carries the
    absorbing value in the critic's target) and nothing is imagined beyond it.

    Args:
        start_obs: (B, D) start states.
        horizon: H.
        act: obs (B, D) -> actions (B, A), the policy's (scaled) actions.
        step: (obs, actions, members (B,)) -> (next obs (B, D), rewards (B,)).
        is_unsafe: next obs (B, D) -> (B,) bool.
        num_members: E, members are drawn from ``range(E)``.
        generator: draws the members (and whatever ``step`` draws with it).
    """
    obs = start_obs
    parts: list[tuple] = []
    for _ in range(horizon):
        if len(obs) == 0:
            break
        actions = act(obs)
        members = torch.randint(num_members, (len(obs),), generator=generator)
        next_obs, rewards = step(obs, actions, members)
        unsafe = is_unsafe(next_obs)
        parts.append((obs, actions, rewards, next_obs, unsafe))
        obs = next_obs[~unsafe]
    return Imagined(*(torch.cat(column) for column in zip(*parts)))


class ImaginedReplay:
    """A ring buffer of imagined transitions (the newest ``capacity``)."""

    def __init__(self, capacity: int, obs_dim: int, action_dim: int):
        self.capacity, self.pos, self.size = int(capacity), 0, 0
        self.obs = torch.zeros(capacity, obs_dim)
        self.next_obs = torch.zeros(capacity, obs_dim)
        self.actions = torch.zeros(capacity, action_dim)
        self.rewards = torch.zeros(capacity, 1)
        self.unsafe = torch.zeros(capacity, 1)

    def add(self, batch: Imagined) -> None:
        n = len(batch.obs)
        if n > self.capacity:
            batch = Imagined(*(getattr(batch, k)[-self.capacity:] for k in ("obs", "actions", "rewards", "next_obs",
                                                                           "unsafe")))
            n = self.capacity
        idx = (self.pos + torch.arange(n)) % self.capacity
        self.obs[idx], self.next_obs[idx], self.actions[idx] = batch.obs, batch.next_obs, batch.actions
        self.rewards[idx, 0], self.unsafe[idx, 0] = batch.rewards, batch.unsafe.float()
        self.pos = int((self.pos + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample(self, n: int, rng: np.random.Generator) -> tuple[torch.Tensor, ...]:
        """obs, actions, rewards, next_obs, dones (zeros: a goal is not imagined), unsafe; (n, ...) each."""
        idx = torch.as_tensor(rng.integers(self.size, size=n))
        return (self.obs[idx], self.actions[idx], self.rewards[idx], self.next_obs[idx], torch.zeros(n, 1),
                self.unsafe[idx])


# ---------------------------------------------------------------------- the learner
class SMBPO(SAC):
    """SB3's SAC with SMBPO's models, imagined replay, mixed batches and absorbing unsafe state.

    Args:
        policy, env, **kwargs: as :class:`stable_baselines3.SAC` (``gradient_steps`` is the SAC updates per
            training call, ``batch_size`` the mixed batch).
        smbpo: the method's settings.
    """

    def __init__(self, policy, env, smbpo: SMBPOConfig = SMBPOConfig(), **kwargs):
        super().__init__(policy, env, **kwargs)
        self.smbpo = smbpo
        obs_dim = int(np.prod(self.observation_space.shape))
        action_dim = int(np.prod(self.action_space.shape))
        self.dynamics = DynamicsEnsemble(obs_dim, action_dim, smbpo.ensemble_size, smbpo.model_hidden)
        self.dynamics_optimizer = torch.optim.Adam(self.dynamics.parameters(), lr=smbpo.model_lr)
        self.classifier = UnsafeClassifier(obs_dim, smbpo.model_hidden)
        self.classifier_optimizer = torch.optim.Adam(self.classifier.parameters(), lr=smbpo.model_lr)
        self.unsafe_labels = np.zeros((self.replay_buffer.buffer_size, self.n_envs), dtype=bool)
        self.reward_range = [math.inf, -math.inf]
        """[r_min, r_max] of the safe real transitions seen so far."""
        self.last_model_fit = None
        """The env step of the last model fit (None: none yet)."""
        self.imagined = ImaginedReplay(smbpo.imagined_capacity, obs_dim, action_dim)
        root = np.random.SeedSequence(0 if self.seed is None else int(self.seed))
        numpy_seed, torch_seed = root.spawn(2)
        self.model_rng = np.random.default_rng(numpy_seed)
        self.torch_rng = torch.Generator().manual_seed(int(torch_seed.generate_state(1)[0]))
        self.model_losses: dict[str, float] = {}
        self.fit_log: list[dict] = []
        """One row per model fit (env steps, C, its bound, the classifier's rates); the trainer drains it."""

    # What the real replay does not hold: the collision labels and the reward range.
    def _store_transition(self, replay_buffer, buffer_action, new_obs, reward, dones, infos) -> None:
        pos = replay_buffer.pos
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
        unsafe = np.array([info.get("collisions", 0) > 0 for info in infos])
        self.unsafe_labels[pos] = unsafe
        safe_rewards = np.asarray(reward, dtype=np.float64)[~unsafe]
        if len(safe_rewards):
            self.reward_range = [min(self.reward_range[0], float(safe_rewards.min())),
                                 max(self.reward_range[1], float(safe_rewards.max()))]

    @property
    def penalty_bound(self) -> float:
        """The paper's lowest C (:func:`penalty`) from the reward range so far (0 before any safe transition)."""
        r_min, r_max = self.reward_range
        return penalty(r_max, r_min, self.gamma, self.smbpo.horizon) if r_min <= r_max else 0.0

    @property
    def penalty(self) -> float:
        """The C charged: ``SMBPOConfig.penalty_c``, or where that is 0 :attr:`penalty_bound`."""
        return self.smbpo.penalty_c if self.smbpo.penalty_c > 0 else self.penalty_bound

    @property
    def unsafe_logit(self) -> float:
        """The classifier's logit at or above which a state counts as unsafe."""
        p = self.smbpo.unsafe_threshold
        return math.log(p / (1.0 - p))

    @torch.no_grad()
    def predict_unsafe(self, next_obs: np.ndarray, chunk: int = 4096) -> np.ndarray:
        """(T,) bool: the classifier calls these (real) next observations unsafe."""
        x = torch.as_tensor(next_obs, dtype=torch.float32)
        return np.concatenate([(self.classifier(x[i:i + chunk]) >= self.unsafe_logit).numpy()
                               for i in range(0, len(x), chunk)]) if len(x) else np.zeros(0, dtype=bool)

    def _recent(self, rows: int) -> tuple[np.ndarray, np.ndarray]:
        """The next observations and collision labels of the newest ``rows`` replay rows (all envs), flat."""
        b = self.replay_buffer
        n = b.buffer_size if b.full else b.pos
        rows = min(int(rows), n)
        idx = (b.pos - 1 - np.arange(rows)) % b.buffer_size
        return (b.next_observations[idx].reshape(rows * self.n_envs, -1),
                self.unsafe_labels[idx].reshape(rows * self.n_envs))

    def _real(self) -> tuple[np.ndarray, ...]:
        """The filled part of the real replay, flat over envs: obs, actions, next obs, rewards (T, 1), unsafe."""
        b = self.replay_buffer
        n = b.buffer_size if b.full else b.pos

        def flat(a):
            return a[:n].reshape(n * self.n_envs, *a.shape[2:])

        return (flat(b.observations), flat(b.actions), flat(b.next_observations), flat(b.rewards)[:, None],
                flat(self.unsafe_labels))

    def fit_models(self) -> None:
        """Fit the dynamics ensemble and the unsafe classifier to the real replay.

        Also measures the classifier on real transitions (:func:`classifier_rates`), kept in
        ``model_losses``: ``heldout_*`` of the classifier before this fit on the transitions gathered
        since the last fit (which it was not trained on), ``fit_*`` of the refitted one on what it was
        trained on (at most :data:`STATISTICS_SAMPLE` of it).
        """
        s = self.smbpo
        heldout = {}
        if self.last_model_fit is not None:
            new_rows = (int(self.num_timesteps) - self.last_model_fit) // self.n_envs
            if new_rows > 0:
                recent_obs, recent_unsafe = self._recent(new_rows)
                heldout = classifier_rates(self.predict_unsafe(recent_obs), recent_unsafe)
        obs, actions, next_obs, rewards, unsafe = self._real()
        nll = self.dynamics.fit((obs, actions, next_obs, rewards), s.model_updates, s.model_batch,
                                self.dynamics_optimizer, self.model_rng)
        bce = self.classifier.fit(next_obs, unsafe, s.model_updates, s.model_batch, self.classifier_optimizer,
                                  self.model_rng)
        some = self.model_rng.choice(len(next_obs), size=min(len(next_obs), STATISTICS_SAMPLE), replace=False)
        fitted = classifier_rates(self.predict_unsafe(next_obs[some]), unsafe[some])
        self.last_model_fit = int(self.num_timesteps)
        self.model_losses = dict(model_nll=nll[-1], unsafe_loss=bce[-1],
                                 **{f"heldout_{k}": v for k, v in heldout.items()},
                                 **{f"fit_{k}": v for k, v in fitted.items()},
                                 **self.reward_model_check(obs[some], actions[some], rewards[some, 0], unsafe[some]))
        self.fit_log.append(dict(env_steps=self.last_model_fit, penalty_c=self.penalty,
                                 penalty_bound=self.penalty_bound, r_min=self.reward_range[0],
                                 r_max=self.reward_range[1], **self.model_losses))

    @torch.no_grad()
    def reward_model_check(self, obs: np.ndarray, actions: np.ndarray, rewards: np.ndarray,
                           unsafe: np.ndarray) -> dict:
        """How the ensemble's reward head reads real safe transitions (whose reward is a function of the speed
        and the action, with no noise): ``reward_error_safe``, the mean absolute error of the ensemble's mean
        prediction; ``reward_std_safe``, the mean predicted standard deviation (what imagined rewards are
        drawn with); ``reward_positive_safe``, the share of draws above 0 (no real reward is)."""
        safe = ~np.asarray(unsafe, dtype=bool)
        if not safe.any():
            return {}
        o, a = (torch.as_tensor(x[safe], dtype=torch.float32) for x in (obs, actions))
        r = torch.as_tensor(rewards[safe], dtype=torch.float32)
        mean, logvar = self.dynamics(o, a)
        std = torch.exp(0.5 * logvar[..., -1])
        draws = mean[..., -1] + std * torch.randn(std.shape, generator=self.torch_rng)
        return dict(reward_error_safe=float((mean[..., -1].mean(0) - r).abs().mean()),
                    reward_std_safe=float(std.mean()), reward_positive_safe=float((draws > 0).float().mean()))

    @torch.no_grad()
    def rollout(self) -> Imagined:
        """Imagined rollouts from ``rollout_batch`` real replay states, added to the imagined replay."""
        s = self.smbpo
        obs = self._real()[0]
        start = torch.as_tensor(obs[self.model_rng.integers(len(obs), size=s.rollout_batch)])
        threshold = self.unsafe_logit
        batch = imagine(start, s.horizon, act=lambda o: self.actor(o, deterministic=False),
                        step=lambda o, a, m: self.dynamics.sample(o, a, m, self.torch_rng),
                        is_unsafe=lambda o: self.classifier(o) >= threshold, num_members=s.ensemble_size,
                        generator=self.torch_rng)
        batch = Imagined(batch.obs, batch.actions, batch.rewards, batch.next_obs.clamp(-1.0, 1.0), batch.unsafe)
        self.imagined.add(batch)
        return batch

    def _real_batch(self, n: int) -> tuple[torch.Tensor, ...]:
        b = self.replay_buffer
        upper = b.buffer_size if b.full else b.pos
        rows, envs = self.model_rng.integers(upper, size=n), self.model_rng.integers(self.n_envs, size=n)

        def pick(a):
            return torch.as_tensor(a[rows, envs], dtype=torch.float32)

        dones = pick(b.dones) * (1.0 - pick(b.timeouts))  # a time limit is no end: bootstrap there
        return (pick(b.observations), pick(b.actions), pick(b.rewards)[:, None], pick(b.next_observations),
                dones[:, None], pick(self.unsafe_labels)[:, None])

    def mixed_batch(self, n: int) -> tuple[torch.Tensor, ...]:
        """obs, actions, rewards, next_obs, dones, unsafe: ``real_ratio`` of ``n`` real, the rest imagined."""
        num_real = n if self.imagined.size == 0 else int(round(self.smbpo.real_ratio * n))
        parts = [self._real_batch(num_real)] if num_real else []
        if num_real < n:
            parts.append(self.imagined.sample(n - num_real, self.model_rng))
        return tuple(torch.cat(column) for column in zip(*parts))

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        s = self.smbpo
        if self.last_model_fit is None or self.num_timesteps - self.last_model_fit >= s.model_period:
            self.fit_models()
        self.rollout()
        self.policy.set_training_mode(True)
        if self.ent_coef_optimizer is None:
            raise ValueError("SMBPO learns its entropy coefficient: leave SAC's ent_coef at 'auto'")
        optimizers = [self.actor.optimizer, self.critic.optimizer, self.ent_coef_optimizer]
        self._update_learning_rate(optimizers)
        value_unsafe = unsafe_value(self.penalty, self.gamma)
        critic_losses, actor_losses, ent_coefs = [], [], []
        for step in range(gradient_steps):
            obs, actions, rewards, next_obs, dones, unsafe = self.mixed_batch(batch_size)
            actions_pi, log_prob = self.actor.action_log_prob(obs)
            log_prob = log_prob.reshape(-1, 1)
            ent_coef = torch.exp(self.log_ent_coef.detach())
            ent_coef_loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
            self.ent_coef_optimizer.zero_grad()
            ent_coef_loss.backward()
            self.ent_coef_optimizer.step()
            with torch.no_grad():
                next_actions, next_log_prob = self.actor.action_log_prob(next_obs)
                next_q = torch.cat(self.critic_target(next_obs, next_actions), dim=1).min(dim=1, keepdim=True).values
                next_v = next_q - ent_coef * next_log_prob.reshape(-1, 1)
                target = absorbing_target(rewards, next_v, dones, unsafe, self.gamma, value_unsafe)
            critic_loss = 0.5 * sum(F.mse_loss(q, target) for q in self.critic(obs, actions))
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()
            q_pi = torch.cat(self.critic(obs, actions_pi), dim=1).min(dim=1, keepdim=True).values
            actor_loss = (ent_coef * log_prob - q_pi).mean()
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()
            if step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)
            critic_losses.append(critic_loss.item())
            actor_losses.append(actor_loss.item())
            ent_coefs.append(ent_coef.item())
        self._n_updates += gradient_steps
        for key, values in (("critic_loss", critic_losses), ("actor_loss", actor_losses), ("ent_coef", ent_coefs)):
            self.logger.record(f"train/{key}", float(np.mean(values)))
        for key, value in (*self.model_losses.items(), ("penalty_c", self.penalty),
                           ("penalty_bound", self.penalty_bound),
                           ("imagined_unsafe_share", float(self.imagined.unsafe[: self.imagined.size].mean())),
                           ("imagined_reward_std", float(self.imagined.rewards[: self.imagined.size].std()))):
            self.logger.record(f"train/{key}", value)

    # The state a checkpoint adds to SAC's (leader.rl.train saves and restores it).
    def extra_state(self) -> dict:
        b = self.replay_buffer
        n = b.buffer_size if b.full else b.pos
        return dict(dynamics=self.dynamics.state_dict(), dynamics_optimizer=self.dynamics_optimizer.state_dict(),
                    classifier=self.classifier.state_dict(),
                    classifier_optimizer=self.classifier_optimizer.state_dict(),
                    unsafe_labels=torch.from_numpy(self.unsafe_labels[:n].copy()),
                    reward_range=[float(v) for v in self.reward_range],
                    last_model_fit=-1 if self.last_model_fit is None else int(self.last_model_fit))

    def load_extra_state(self, state: dict) -> None:
        self.dynamics.load_state_dict(state["dynamics"])
        self.dynamics_optimizer.load_state_dict(state["dynamics_optimizer"])
        self.classifier.load_state_dict(state["classifier"])
        self.classifier_optimizer.load_state_dict(state["classifier_optimizer"])
        labels = state["unsafe_labels"].numpy()
        self.unsafe_labels[: len(labels)] = labels
        self.reward_range = list(state["reward_range"])
        self.last_model_fit = None if state["last_model_fit"] < 0 else int(state["last_model_fit"])


def make_smbpo(env, *, smbpo: SMBPOConfig = SMBPOConfig(), hidden: int = 256, **sac_kwargs) -> SMBPO:
    """An SMBPO learner on ``env`` (a Gymnasium env or an SB3 VecEnv with a continuous action Box).

    SAC's twin critics (the paper's SAC); the policy is :class:`leader.rl.esac.ESACPolicy` without an
    abort, so that both baselines count their decisions alike.

    Args:
        smbpo: the method's settings.
        hidden: width of the actor's and each critic's two hidden layers.
        sac_kwargs: passed to :class:`stable_baselines3.SAC` (``learning_rate``, ``buffer_size``, ``batch_size``,
            ``gamma``, ``learning_starts``, ``gradient_steps``, ``seed``, ...).
    """
    model = SMBPO(ESACPolicy, env, smbpo=smbpo, policy_kwargs=policy_kwargs(hidden), device="cpu", **sac_kwargs)
    model.set_logger(esac.silent_logger())
    return model


def policy_kwargs(hidden: int) -> dict:
    """SMBPO's policy options: SAC's twin critics, no abort, two hidden layers of ``hidden``."""
    return esac.policy_kwargs(2, None, hidden)
