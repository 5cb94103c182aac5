"""The attention generator G(b, z, eps) and the critic C(b, z, q) (paper section 5, appendix B).

Generator: [b, z, eps] -> 10 fully connected ReLU layers -> GRU cell (history
within an episode) -> 2 fully connected layers -> per-agent masked softmax -> q.
Critic: [b, z, q] -> 6 fully connected ReLU layers -> GRU cell -> 3 fully
connected layers -> one value (``NetConfig.critic = "flat"``, the paper's).

The per-agent critic (``critic = "agents"``): the same layers read [b, z] alone
and give the state's value; q enters through one small network shared by all
agent slots, psi(ego, agent i, its intentions, b_i, q_i, log q_i / b_i), summed
over the observed agents. A q-difference at a state is then a sum of per-agent
terms, each learnt from every slot of every sample (20 times the data of one
weight per slot), which is what the generator's gradient reads.

Widths: every hidden layer and GRU state is ``hidden`` wide (default 128): G's
inference is well under a millisecond on one CPU core at 20 slots x 6
intentions (``bench/train.py`` measures it).

Defensive mixture. The attention the planner samples from is
``q = (1 - mix) q_G + mix b`` (Hesterberg 1995; Owen & Zhou 2000), with q_G
the generator's own masked softmax and b the belief, normalised over the
valid intentions. Since q >= mix b, every importance weight p/q = b/q is at
most ``1 / mix``, and the per-agent effective sample share
``1 / sum b^2 / q`` is at least ``mix``: however sure G is, the K scenarios
keep saying something about the belief. ``mix = 0`` is G alone.

Behaviours (``NetConfig.num_behaviours`` = B > 0). Each agent also has a
behaviour towards the ego (:data:`leader.driving.model.BEHAVIOURS`), with its
own belief. Then b's encoding ends with the behaviour belief (N x B), and q is
per agent the intention attention followed by the behaviour proposal, (N, M +
B): G's head gives a masked softmax over each of the two groups, each mixed
with its own belief, and the critic reads both. The planner draws each
agent's intention and behaviour from the two (their product).

Tilt (``NetConfig.tilt`` > 0). G's head tilts the belief rather than replacing
it: per group ``q_G ∝ b exp(tilt tanh(head))``. G starts at the belief exactly
(the head's last layer is zero), so it needs no warm start towards b, and the
game can move each agent's q_G at most a factor ``exp(2 tilt)`` from b either
way, which bounds every weight p/q_G by ``exp(2 tilt)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from leader.learning.encoding import AGENT_FEATURES, EGO_FEATURES, INTENTION_FEATURES, belief_dim, obs_dim

CRITICS = ("flat", "agents")
"""The critic's forms (:attr:`NetConfig.critic`)."""


@dataclass(frozen=True)
class NetConfig:
    """Sizes of both networks.

    Attributes:
        num_slots: exo-agent slots N.
        num_intentions: intentions per agent M.
        hidden: width of every hidden layer and GRU state.
        noise_dim: size of the reparameterisation noise eps ~ N(0, I).
        generator_layers: fully connected layers before G's GRU (paper: 10).
        critic_layers: fully connected layers before C's GRU (paper: 6).
        mix: share of the belief b in the attention, ``q = (1 - mix) q_G + mix b``
            (unitless, in [0, 1]; weights p/q are at most 1 / mix). Not a size, but
            part of what G computes, so it is saved with the sizes; checkpoints
            without it load as 0 (G alone).
        num_behaviours: behaviours per agent B that G attends over as well (0: intentions
            only, every checkpoint before it; else :data:`leader.driving.model.NUM_BEHAVIOURS`).
        tilt: 0 (every checkpoint before it): G's head gives q_G's logits. Above 0 [nats]: G
            tilts the belief instead, ``q_G ∝ b exp(tilt tanh(head))`` per group, its head's
            last layer starting at zero, so that G starts at q_G = b exactly and
            ``q_G / b`` stays within ``exp(±2 tilt)`` (every weight p/q_G at most
            ``exp(2 tilt)``).
        critic: the critic's form, one of :data:`CRITICS`: ``flat`` (the paper's; every
            checkpoint before it) or ``agents`` (a state value plus per-agent terms in q, one
            network shared by the slots; see the module's docstring).
    """

    num_slots: int = 20
    num_intentions: int = 6
    hidden: int = 128
    noise_dim: int = 16
    generator_layers: int = 10
    critic_layers: int = 6
    mix: float = 0.0
    num_behaviours: int = 0
    tilt: float = 0.0
    critic: str = "flat"

    def __post_init__(self):
        for name in ("num_slots", "num_intentions", "hidden", "generator_layers", "critic_layers"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1")
        if self.noise_dim < 0 or self.num_behaviours < 0:
            raise ValueError("noise_dim and num_behaviours must be non-negative")
        if not 0.0 <= self.mix <= 1.0:
            raise ValueError(f"mix must lie in [0, 1], not {self.mix}")
        if not 0.0 <= self.tilt < float("inf"):
            raise ValueError(f"tilt must be a finite non-negative number of nats, not {self.tilt}")
        if self.critic not in CRITICS:
            raise ValueError(f"critic must be one of {', '.join(CRITICS)}, not {self.critic!r}")

    @property
    def b_dim(self) -> int:
        """The encoded belief: b and its valid flags, then the behaviour belief (if any)."""
        return belief_dim(self.num_slots, self.num_intentions) + self.num_slots * self.num_behaviours

    @property
    def z_dim(self) -> int:
        return obs_dim(self.num_slots, self.num_intentions)

    @property
    def q_width(self) -> int:
        """Entries of q per agent: M intentions, then B behaviours."""
        return self.num_intentions + self.num_behaviours

    @property
    def q_dim(self) -> int:
        return self.num_slots * self.q_width

    def belief_q(self, b: torch.Tensor) -> torch.Tensor:
        """(B, N, q_width) the belief in q's layout, from the encoded belief ``b`` (B, b_dim): each
        agent's intention belief, then its behaviour belief."""
        n, m = self.num_slots, self.num_intentions
        intentions = b[:, : n * m].reshape(-1, n, m)
        if not self.num_behaviours:
            return intentions
        start = belief_dim(n, m)
        return torch.cat([intentions, b[:, start:].reshape(-1, n, self.num_behaviours)], dim=-1)


def _mlp(sizes: list[int], last_relu: bool) -> nn.Sequential:
    layers: list[nn.Module] = []
    for k, (a, b) in enumerate(zip(sizes, sizes[1:])):
        layers.append(nn.Linear(a, b))
        if last_relu or k < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def masked_softmax(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Softmax over the last axis on ``mask``-ed entries only; all-masked rows give zeros."""
    neg = torch.finfo(logits.dtype).min
    z = torch.where(mask, logits, torch.full_like(logits, neg))
    z = z - z.max(dim=-1, keepdim=True).values
    e = torch.exp(z) * mask
    total = e.sum(dim=-1, keepdim=True)
    return torch.where(total > 0, e / total.clamp_min(1e-30), torch.zeros_like(e))


def defensive_mixture(q: torch.Tensor, belief: torch.Tensor, mask: torch.Tensor, mix: float) -> torch.Tensor:
    """``(1 - mix) q + mix b``, with b the belief normalised over ``mask`` (uniform there where it has no mass).

    Args:
        q: (B, N, M) attention, zero off ``mask``, rows summing to one on it.
        belief: (B, N, M) belief probabilities (any non-negative weights; renormalised on ``mask``).
        mask: (B, N, M) bool, valid intentions.
        mix: the belief's share, in [0, 1]; 0 returns ``q`` itself.

    Returns:
        (B, N, M): zero off ``mask``; where b > 0, b / result <= 1 / mix.
    """
    if mix == 0.0:
        return q
    return (1.0 - mix) * q + mix * normalise_on(belief, mask)


def normalise_on(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Rows of non-negative weights ``x`` (..., M) normalised over ``mask``; rows without mass there
    become uniform on ``mask`` (all-masked rows stay zero)."""
    x = torch.where(mask, x.clamp_min(0.0), torch.zeros_like(x))
    total = x.sum(dim=-1, keepdim=True)
    uniform = mask / mask.sum(dim=-1, keepdim=True).clamp_min(1)
    return torch.where(total > 0, x / torch.where(total > 0, total, torch.ones_like(total)), uniform)


def by_group(fn, first: int, *tensors: torch.Tensor, **kw) -> torch.Tensor:
    """``fn`` applied to the last axis's first ``first`` entries of every tensor and, apart, to the
    rest, the two results joined again (one call on the whole where ``first`` is the whole axis):
    the intentions and the behaviours of q are two distributions per agent."""
    if first >= tensors[0].shape[-1]:
        return fn(*tensors, **kw)
    return torch.cat([fn(*(t[..., :first] for t in tensors), **kw), fn(*(t[..., first:] for t in tensors), **kw)],
                     dim=-1)


class Generator(nn.Module):
    """G(b, z, eps) -> q, with a GRU cell that carries history within an episode."""

    def __init__(self, config: NetConfig):
        super().__init__()
        self.config = config
        c = config
        self.body = _mlp([c.b_dim + c.z_dim + c.noise_dim] + [c.hidden] * c.generator_layers, last_relu=True)
        self.gru = nn.GRUCell(c.hidden, c.hidden)
        self.head = _mlp([c.hidden, c.hidden, c.q_dim], last_relu=False)
        if c.tilt > 0.0:  # a tilt of the belief starts at none: q_G = b
            nn.init.zeros_(self.head[-1].weight)
            nn.init.zeros_(self.head[-1].bias)

    def initial_state(self, batch: int = 1) -> torch.Tensor:
        return torch.zeros(batch, self.config.hidden)

    def forward(self, b: torch.Tensor, z: torch.Tensor, eps: torch.Tensor, mask: torch.Tensor,
                h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The attention the planner samples from (G's own, mixed with the belief) and the next GRU state.

        Args and shapes as :meth:`own`; ``config.mix`` of the belief block of ``b``
        is mixed in (:func:`defensive_mixture`).
        """
        q, h = self.own(b, z, eps, mask, h)
        c = self.config
        return by_group(defensive_mixture, c.num_intentions, q, c.belief_q(b), mask, mix=c.mix), h

    def own(self, b: torch.Tensor, z: torch.Tensor, eps: torch.Tensor, mask: torch.Tensor,
            h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """G's own attention q_G (before the mixture with the belief) and the next GRU state.

        Args:
            b: (B, b_dim) encoded belief (``leader.learning.encoding``: b, then the valid flags,
                then the behaviour belief where G attends over behaviours).
            z: (B, z_dim) encoded observation.
            eps: (B, noise_dim) standard normal noise.
            mask: (B, N, q_width) bool, valid intentions (then valid behaviours: the agent's).
            h: (B, hidden) GRU state.

        Returns:
            q (B, N, q_width), and the new GRU state (B, hidden).
        """
        c = self.config
        x = self.body(torch.cat([b, z, eps], dim=-1))
        h = self.gru(x, h)
        logits = self.head(h).view(-1, c.num_slots, c.q_width)
        if c.tilt > 0.0:
            belief = by_group(normalise_on, c.num_intentions, c.belief_q(b).float(), mask)
            logits = torch.log(belief.clamp_min(1e-12)) + c.tilt * torch.tanh(logits)
        return by_group(masked_softmax, c.num_intentions, logits, mask), h


class Critic(nn.Module):
    """C(b, z, q) -> the planner's value, with its own GRU cell (``NetConfig.critic``: flat or per agent)."""

    def __init__(self, config: NetConfig):
        super().__init__()
        self.config = config
        c = config
        q_in = c.q_dim if c.critic == "flat" else 0
        self.body = _mlp([c.b_dim + c.z_dim + q_in] + [c.hidden] * c.critic_layers, last_relu=True)
        self.gru = nn.GRUCell(c.hidden, c.hidden)
        self.head = _mlp([c.hidden, c.hidden, c.hidden, 1], last_relu=False)
        if c.critic == "agents":
            self.psi = _mlp([slot_features_dim(c), c.hidden, c.hidden, c.hidden, 1], last_relu=False)

    def initial_state(self, batch: int = 1) -> torch.Tensor:
        return torch.zeros(batch, self.config.hidden)

    def forward(self, b: torch.Tensor, z: torch.Tensor, q: torch.Tensor,
                h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Value (B,) and the new GRU state (B, hidden); q is (B, N, q_width) or (B, q_dim)."""
        q = q.reshape(q.shape[0], self.config.num_slots, self.config.q_width).float()
        if self.config.critic == "flat":
            h = self.gru(self.body(torch.cat([b, z, q.reshape(q.shape[0], -1)], dim=-1)), h)
            return self.head(h).squeeze(-1), h
        state, terms, h = self.split(b, z, q, h)
        return state + terms, h

    def split(self, b: torch.Tensor, z: torch.Tensor, q: torch.Tensor, h: torch.Tensor
              ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The per-agent critic's value in its two parts, the state's (B,) and the agents' terms summed (B,),
        and the new GRU state."""
        if self.config.critic != "agents":
            raise ValueError("only the per-agent critic splits its value")
        h = self.gru(self.body(torch.cat([b, z], dim=-1)), h)
        return self.head(h).squeeze(-1), self.agent_terms(b, z, q).sum(dim=-1), h

    def agent_terms(self, b: torch.Tensor, z: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """(B, N) psi of each observed agent's slot (0 for an empty one); the per-agent critic only."""
        x, observed = slot_features(self.config, b, z, q)
        return self.psi(x).squeeze(-1) * observed


def slot_features_dim(config: NetConfig) -> int:
    """Width of :func:`slot_features`' rows."""
    m, w = config.num_intentions, config.q_width
    return EGO_FEATURES + AGENT_FEATURES + m * INTENTION_FEATURES + 2 * m + config.num_behaviours + 2 * w


def slot_features(config: NetConfig, b: torch.Tensor, z: torch.Tensor, q: torch.Tensor
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """Each agent slot's inputs to the per-agent critic, (B, N, F), and whether the slot is observed (B, N).

    Per slot: the ego block, the agent's block, its intentions' blocks, its
    intention belief and valid flags, its behaviour belief, its q, and
    log(q / b) entry by entry (0 where b is 0, clipped to [-5, 5] nats).
    """
    n, m, nb = config.num_slots, config.num_intentions, config.num_behaviours
    rows = b.shape[0]
    q = q.reshape(rows, n, config.q_width).float()
    ego = z[:, :EGO_FEATURES]
    agents = z[:, EGO_FEATURES:EGO_FEATURES + n * AGENT_FEATURES].reshape(rows, n, AGENT_FEATURES)
    intentions = z[:, EGO_FEATURES + n * AGENT_FEATURES:].reshape(rows, n, m * INTENTION_FEATURES)
    valid = b[:, n * m:2 * n * m].reshape(rows, n, m)
    prior = config.belief_q(b)
    ratio = torch.where(prior > 0, torch.log(q.clamp_min(1e-6) / prior.clamp_min(1e-6)), torch.zeros_like(q))
    parts = [ego[:, None].expand(rows, n, EGO_FEATURES), agents, intentions, prior[..., :m], valid]
    if nb:
        parts.append(prior[..., m:])
    x = torch.cat(parts + [q, ratio.clamp(-5.0, 5.0)], dim=-1)
    return x, agents[..., 0]
