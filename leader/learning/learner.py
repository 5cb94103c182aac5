"""The learner: fit the critic to the planner's values, train the generator against it.

Critic: minimise (C(b, z, q) - V-hat)^2 (paper eq. 8). Generator: minimise
C(b, z, G(b, z, eps)) with the critic frozen (eq. 9, with the noise eps of the
reparameterisation). GRU states come from the replay samples (see
``leader.learning.replay``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass

import numpy as np
import torch

from leader.learning.networks import Critic, Generator, NetConfig, by_group, normalise_on


WARM_STARTS = ("none", "ttc", "belief")
"""What G may imitate during warm-up (:attr:`LearnerConfig.warm_start`)."""


@dataclass(frozen=True)
class LearnerConfig:
    """Optimisation settings.

    Attributes:
        lr_critic: Adam learning rate of the critic (reference code: 1e-4).
        lr_generator: Adam learning rate of the generator.
        batch: samples per update.
        value_scale: V-hat is divided by this before fitting (keeps the
            critic's targets of order one; collisions cost hundreds).
        grad_clip: clip each network's gradient norm at this.
        warm_start: while only the critic trains (warm-up), also fit G's own q
            (before the mixture with b) to this attention by KL(target || q_G)
            per agent: ``ttc`` (the samples' ``q_ttc``, DESPOT-TTC's q), ``belief``
            (b) or ``none``; the minimax game then starts from it.
        lr_warm_start: the generator's Adam learning rate in the warm start's
            steps (None: ``lr_generator``); an imitation of a fixed target can
            take a larger one than the game.
        pair_weight: weight of the critic's paired loss (0: none, every run before
            it): over the counterfactual rows that carry their real plan
            (``q_real``, ``value_real``), the squared error of the critic's
            q-difference C(q) - C(q_real) against the planner's V-hat(q) -
            V-hat(q_real) / value_scale, both at the row's state. The state's
            value cancels in it, so it fits what the generator's gradient reads.
        critic_on_replay: the critic fits the on-policy rows (``batch``) as well as the
            counterfactual ones; False: the counterfactual rows alone (the closed-loop signal's,
            :mod:`leader.learning.closed_loop_signal`, whose on-policy rows carry V-hat, not the
            signal's cost).
    """

    lr_critic: float = 1e-4
    lr_generator: float = 1e-4
    batch: int = 128
    value_scale: float = 10.0
    grad_clip: float = 10.0
    warm_start: str = "none"
    lr_warm_start: float | None = None
    pair_weight: float = 0.0
    critic_on_replay: bool = True

    def __post_init__(self):
        if not (self.lr_critic > 0 and self.lr_generator > 0 and self.value_scale > 0 and self.grad_clip > 0):
            raise ValueError("learning rates, value_scale and grad_clip must be positive")
        if self.lr_warm_start is not None and not self.lr_warm_start > 0:
            raise ValueError(f"lr_warm_start must be positive (or None), not {self.lr_warm_start}")
        if self.batch < 1:
            raise ValueError("batch must be at least 1")
        if not 0.0 <= self.pair_weight < float("inf"):
            raise ValueError(f"pair_weight must be finite and non-negative, not {self.pair_weight}")
        if self.warm_start not in WARM_STARTS:
            raise ValueError(f"warm_start must be one of {', '.join(WARM_STARTS)}, not {self.warm_start!r}")


class Learner:
    """Both networks and their optimisers."""

    def __init__(self, net: NetConfig, config: LearnerConfig, seed: int):
        self.net_config = net
        self.config = config
        torch.manual_seed(seed)
        self.generator = Generator(net)
        self.critic = Critic(net)
        self.opt_generator = torch.optim.Adam(self.generator.parameters(), lr=config.lr_generator)
        self.opt_critic = torch.optim.Adam(self.critic.parameters(), lr=config.lr_critic)
        self.noise = torch.Generator().manual_seed(seed + 1)
        self.updates = 0

    def update(self, batch: dict[str, np.ndarray], train_generator: bool,
               critic_extra: dict[str, np.ndarray] | None = None, warm_up: bool | None = None
               ) -> dict[str, float]:
        """One critic step, and one generator step unless in warm-up (or gated); in warm-up, the warm
        start's step instead, if any.

        ``critic_extra``: more rows for the critic's step only (the counterfactual
        samples); the generator and the warm start learn from ``batch``'s states alone.
        ``warm_up``: whether this update is in warm-up; None: whenever the generator
        does not train. A gated generator after warm-up (``train_generator`` and
        ``warm_up`` both False) takes neither step.
        """
        if warm_up is None:
            warm_up = not train_generator
        if train_generator and warm_up:
            raise ValueError("the generator does not train in warm-up")
        t = {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in batch.items()}
        critic_keys = ("b", "z", "q", "value", "h_critic")
        if not self.config.critic_on_replay:
            if critic_extra is None:
                raise ValueError("this critic fits the counterfactual rows alone (critic_on_replay False): "
                                 "give them as critic_extra")
            c = {k: torch.from_numpy(np.ascontiguousarray(critic_extra[k])) for k in critic_keys}
        else:
            c = t if critic_extra is None else {
                k: torch.from_numpy(np.ascontiguousarray(np.concatenate([batch[k], critic_extra[k]])))
                for k in critic_keys}
        own = len(t["value"]) if self.config.critic_on_replay else 0  # where the extra rows start in c
        paired = self.config.pair_weight > 0 and critic_extra is not None and "q_real" in critic_extra
        if paired and self.net_config.critic == "agents":
            # The agents' terms learn from the paired loss alone: in the value loss they are constants, so
            # that the state's noise (most of V-hat's spread) does not reach them.
            state, terms, _ = self.critic.split(c["b"], c["z"], c["q"], c["h_critic"])
            v, alt = state + terms.detach(), terms
        else:
            v, _ = self.critic(c["b"], c["z"], c["q"], c["h_critic"])
            alt = v
        critic_loss = torch.mean((v - c["value"].float() / self.config.value_scale) ** 2)
        out = {"critic_loss": float(critic_loss.detach())}
        pair = self.pair_loss(critic_extra, alt[own:]) if paired else None
        if pair is not None:
            out["pair_loss"] = float(pair.detach())
            critic_loss = critic_loss + self.config.pair_weight * pair
        self.opt_critic.zero_grad()
        critic_loss.backward()
        torch.nn.utils.clip_grad_norm_(self.critic.parameters(), self.config.grad_clip)
        self.opt_critic.step()
        if train_generator:
            for p in self.critic.parameters():
                p.requires_grad_(False)
            eps = torch.randn(len(t["value"]), self.net_config.noise_dim, generator=self.noise)
            q, _ = self.generator(t["b"], t["z"], eps, t["mask"], t["h_gen"])
            value, _ = self.critic(t["b"], t["z"], q, t["h_critic"])
            gen_loss = value.mean()
            self.opt_generator.zero_grad()
            gen_loss.backward()
            torch.nn.utils.clip_grad_norm_(self.generator.parameters(), self.config.grad_clip)
            self.opt_generator.step()
            for p in self.critic.parameters():
                p.requires_grad_(True)
            out["generator_loss"] = float(gen_loss.detach())
        elif warm_up and self.config.warm_start != "none":
            out["warm_start_loss"] = self.warm_start_step(t)
        self.updates += 1
        return out

    def pair_loss(self, rows: dict[str, np.ndarray] | None, alt: torch.Tensor | None = None
                  ) -> torch.Tensor | None:
        """The paired loss (:attr:`LearnerConfig.pair_weight`) over ``rows``' rows that carry their real plan;
        None where it is off or no row has a real plan.

        ``alt``: the critic's part that a q-difference reads, of each of ``rows`` (its values; the
        per-agent critic's agents' terms summed), where the caller has it already; else worked out here.
        """
        if not self.config.pair_weight or rows is None or "q_real" not in rows:
            return None
        has = np.flatnonzero(np.abs(rows["q_real"]).reshape(len(rows["q_real"]), -1).sum(axis=1) > 0)
        if not len(has):
            return None
        t = {k: torch.from_numpy(np.ascontiguousarray(rows[k][has]))
             for k in ("b", "z", "q", "q_real", "value", "value_real", "h_critic")}

        def part(q):  # the per-agent critic's state part cancels in a difference at one state
            if self.net_config.critic == "agents":
                return self.critic.agent_terms(t["b"], t["z"], q).sum(dim=-1)
            return self.critic(t["b"], t["z"], q, t["h_critic"])[0]

        here = part(t["q"]) if alt is None else alt[torch.from_numpy(has)]
        target = (t["value"].float() - t["value_real"].float()) / self.config.value_scale
        return torch.mean((here - part(t["q_real"]) - target) ** 2)

    def warm_start_step(self, t: dict[str, torch.Tensor]) -> float:
        """One step of G's own q towards the warm start's target: mean per-agent KL(target || q_G).

        Agents whose target has no mass on their valid intentions (samples
        without a TTC target) do not count.
        """
        c = self.net_config
        mask = t["mask"]
        raw = t["q_ttc"] if self.config.warm_start == "ttc" else c.belief_q(t["b"])
        raw = torch.where(mask, raw.float().clamp_min(0.0), torch.zeros_like(raw, dtype=torch.float32))
        m = c.num_intentions
        counted = raw[..., :m].sum(dim=-1) > 0
        # Each group (the intentions; the behaviours, where G attends over them) normalised apart:
        # the loss is the sum of the two KLs.
        target = by_group(normalise_on, m, raw, mask)
        eps = torch.randn(len(mask), c.noise_dim, generator=self.noise)
        q, _ = self.generator.own(t["b"], t["z"], eps, mask, t["h_gen"])
        terms = torch.where(target > 0, target * (torch.log(target.clamp_min(1e-30)) -
                                                  torch.log(q.clamp_min(1e-30))), torch.zeros_like(q))
        loss = (terms.sum(dim=-1) * counted).sum() / counted.sum().clamp_min(1)
        self.opt_generator.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.generator.parameters(), self.config.grad_clip)
        lr = self.config.lr_warm_start
        groups = self.opt_generator.param_groups
        if lr is not None:  # the warm start's own rate for this step, the game's after it
            for g in groups:
                g["lr"] = lr
        self.opt_generator.step()
        if lr is not None:
            for g in groups:
                g["lr"] = self.config.lr_generator
        return float(loss.detach())

    @torch.no_grad()
    def critic_values(self, rows: dict[str, np.ndarray], chunk: int = 1024) -> tuple[np.ndarray, float]:
        """The critic's value of each row in V-hat's units (R,), and its loss on them (eq. 8's MSE)."""
        n = len(rows["value"])
        out = np.zeros(n, np.float64)
        for a in range(0, n, chunk):
            t = {k: torch.from_numpy(np.ascontiguousarray(rows[k][a:a + chunk])) for k in ("b", "z", "q", "h_critic")}
            out[a:a + chunk] = self.critic(t["b"], t["z"], t["q"], t["h_critic"])[0].double().numpy()
        target = np.asarray(rows["value"], np.float64) / self.config.value_scale
        loss = float(np.mean((out - target) ** 2)) if n else float("nan")
        return out * self.config.value_scale, loss

    def tensors(self) -> dict[str, torch.Tensor]:
        """Everything a checkpoint needs, as flat named tensors."""
        out = {f"generator.{k}": v for k, v in self.generator.state_dict().items()}
        out.update({f"critic.{k}": v for k, v in self.critic.state_dict().items()})
        for name, opt in (("opt_generator", self.opt_generator), ("opt_critic", self.opt_critic)):
            for pid, st in opt.state_dict()["state"].items():
                for k, v in st.items():
                    out[f"{name}.{pid}.{k}"] = torch.as_tensor(v)
        out["noise_state"] = self.noise.get_state()
        return out

    def meta(self) -> dict:
        return {"net": asdict(self.net_config), "learner": asdict(self.config), "updates": self.updates}

    def load(self, tensors: dict[str, torch.Tensor], meta: dict, source: str = "checkpoint") -> None:
        """Restore from :meth:`tensors` / :meth:`meta`; a size mismatch is a clear error."""
        from leader.learning.checkpoint import CheckpointError

        try:
            saved = NetConfig(**meta["net"])  # fields newer than the checkpoint take their defaults
        except (KeyError, TypeError, ValueError):
            saved = None
        if saved != self.net_config:
            raise CheckpointError(source, f"network sizes {meta.get('net')} do not match {asdict(self.net_config)}")
        for prefix, module in (("generator.", self.generator), ("critic.", self.critic)):
            state = {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}
            try:
                module.load_state_dict(state)
            except RuntimeError as exc:
                raise CheckpointError(source, f"{prefix[:-1]} weights do not fit: {exc}") from None
        for name, opt in (("opt_generator", self.opt_generator), ("opt_critic", self.opt_critic)):
            sd = opt.state_dict()
            state = {}
            for key, v in tensors.items():
                if key.startswith(name + "."):
                    _, pid, k = key.split(".", 2)
                    state.setdefault(int(pid), {})[k] = v
            sd["state"] = state
            opt.load_state_dict(sd)
        if "noise_state" in tensors:
            self.noise.set_state(tensors["noise_state"])
        self.updates = int(meta.get("updates", 0))


def load_generator(tensors: dict[str, torch.Tensor], meta: dict, source: str = "checkpoint",
                   mix: float | None = None) -> Generator:
    """Only the generator of a checkpoint (what planning at test time needs).

    ``mix`` replaces the checkpoint's defensive mixture (``NetConfig.mix``; a
    checkpoint without one has 0); None keeps it.
    """
    from leader.learning.checkpoint import CheckpointError

    try:
        net = NetConfig(**meta["net"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(source, f"no usable network sizes in the metadata ({exc})") from None
    if mix is not None:
        net = dataclasses.replace(net, mix=float(mix))
    gen = Generator(net)
    state = {k[len("generator."):]: v for k, v in tensors.items() if k.startswith("generator.")}
    try:
        gen.load_state_dict(state)
    except RuntimeError as exc:
        raise CheckpointError(source, f"generator weights do not fit: {exc}") from None
    gen.eval()
    return gen
