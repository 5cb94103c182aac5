"""Why a planner collides: what its attention looks at, and how fast the ego was going when it was hit.

Replays episodes of the evaluation protocol (the same jobs, hence the same
seeds, routes and crowds as the table's first runs) step by step and
measures, per planner:

- collisions and the ego's speed at each one (a collision at walking pace or
  standing still is one the ego could hardly have avoided; the reward charges
  ``20 (v^2 + 0.5)``, so fast collisions dominate the cumulative reward);
- the attention q on *contested* agents (two or more valid intentions): its
  largest entry, how often its favourite intention is the belief's favourite
  or the one with the shortest time to collision (DESPOT-TTC's favourite,
  where TTC is not tied), and the belief mass b on q's favourite;
- the effective sample size of importance sampling with q for the belief b,
  as a share of the scenarios: per agent ``1 / sum_theta b^2 / q`` (1 when
  q = b), and per decision the product over the contested agents (their
  intentions are sampled independently). A share near 0 means the K sampled
  scenarios say almost nothing about the belief.

Its critic check asks whether LEADER's critic knows what q does to the
planner: along LEADER's own episodes, at every ``every``-th decision, the
planner plans again from the same belief and observation with LEADER's q,
uniform q and TTC's q (the same fresh seeds for each), and the critic values
the same three. If the critic's differences between them do not follow the
planner's, a generator that minimises the critic learns nothing about the
planner.

    leader eval --diagnose attention --runs 30 --steps 80 --out results/table1   # OUT/diagnostics.json
    leader eval --diagnose critic --runs 15 --every 6 --steps 80 --out results/table1   # OUT/critic_check.json
    leader eval --diagnose replay --run-dir runs/leader-s1 --out results/table1   # OUT/replay_fit.json
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from leader.despot import importance
from leader.metrics import STOPPED_SPEED  # [m/s] an ego this slow at a collision was (nearly) standing still

CONTESTED_MIN = 2  # valid intentions that make an agent contested
TIE_TOL = 1e-9


def attention_stats(q: np.ndarray, belief: np.ndarray, ttc_scores: np.ndarray, valid: np.ndarray) -> dict:
    """One decision's attention measures (arrays (N, M); ``valid`` masks real intentions of real agents).

    Returns sums and counts (so that decisions can be pooled) under the keys
    ``contested``, ``max_q``, ``agree_b``, ``agree_ttc``, ``ttc_untied``,
    ``b_at_q``, ``agent_ess`` (the per-agent ESS shares) and the decision's
    ``log_ess`` (natural log of the joint ESS share; 0 when no agent is
    contested).
    """
    q = np.where(valid, q, 0.0)
    b = np.where(valid, belief, 0.0)
    contested = valid.sum(axis=1) >= CONTESTED_MIN
    out = dict(contested=int(contested.sum()), max_q=0.0, agree_b=0, agree_ttc=0, ttc_untied=0, b_at_q=0.0,
               log_ess=0.0, agent_ess=0.0)
    if not contested.any():
        return out
    qc, bc, vc = q[contested], b[contested], valid[contested]
    tc = np.where(vc, ttc_scores[contested], -np.inf)
    fav = qc.argmax(axis=1)
    rows = np.arange(len(qc))
    out["max_q"] = float(qc.max(axis=1).sum())
    out["agree_b"] = int((fav == bc.argmax(axis=1)).sum())
    t_best = tc.max(axis=1)
    untied = (np.sum(vc & (np.abs(tc - t_best[:, None]) <= TIE_TOL), axis=1) == 1)
    out["ttc_untied"] = int(untied.sum())
    out["agree_ttc"] = int((untied & (fav == tc.argmax(axis=1))).sum())
    out["b_at_q"] = float(bc[rows, fav].sum())
    ess = importance.ess_share(bc, qc)
    out["log_ess"] = float(np.log(ess).sum())
    out["agent_ess"] = float(ess.sum())
    return out


@dataclass
class PlannerDiagnostics:
    """Pooled measures of one planner's episodes."""

    planner: str
    episodes: int = 0
    steps: int = 0
    collision_speeds: list = field(default_factory=list)
    contested: int = 0
    max_q: float = 0.0
    agree_b: int = 0
    agree_ttc: int = 0
    ttc_untied: int = 0
    b_at_q: float = 0.0
    agent_ess: float = 0.0
    log_ess: list = field(default_factory=list)

    def add(self, stats: dict) -> None:
        for k in ("contested", "max_q", "agree_b", "agree_ttc", "ttc_untied", "b_at_q", "agent_ess"):
            setattr(self, k, getattr(self, k) + stats[k])
        if stats["contested"]:
            self.log_ess.append(stats["log_ess"])

    def summary(self) -> dict:
        from leader.driving.reward import collision_penalty

        speeds = np.asarray(self.collision_speeds, dtype=float)
        n = max(self.contested, 1)
        ess = np.exp(np.asarray(self.log_ess)) if self.log_ess else np.array([np.nan])
        return dict(
            planner=self.planner, episodes=self.episodes, steps=self.steps, collisions=int(len(speeds)),
            collisions_per_1000_steps=1000.0 * len(speeds) / max(self.steps, 1),
            collision_speed_mean=float(speeds.mean()) if len(speeds) else None,
            collision_speed_median=float(np.median(speeds)) if len(speeds) else None,
            collisions_ego_stopped_share=float(np.mean(speeds < STOPPED_SPEED)) if len(speeds) else None,
            collision_penalty_per_episode=float(collision_penalty(speeds).sum() / max(self.episodes, 1)),
            contested_agent_decisions=self.contested, mean_max_q=self.max_q / n,
            q_favourite_is_b_favourite=self.agree_b / n,
            q_favourite_is_ttc_favourite=self.agree_ttc / max(self.ttc_untied, 1),
            mean_b_on_q_favourite=self.b_at_q / n, agent_ess_share_mean=self.agent_ess / n,
            ess_share_median=float(np.median(ess)), ess_share_below_0_1=float(np.mean(ess < 0.1)))


def diagnose(jobs, progress=None) -> dict[str, PlannerDiagnostics]:
    """Replay ``jobs`` (protocol jobs) step by step and pool the measures per planner."""
    from leader.attention import TTCAttention
    from leader.evaluation.protocol import job_episode

    ttc = TTCAttention()
    out: dict[str, PlannerDiagnostics] = {}
    for job in jobs:
        d = out.setdefault(job.planner, PlannerDiagnostics(job.planner))
        ep = job_episode(job, job.steps)
        while not ep.done:
            rec = ep.step()
            z = rec.obs
            valid = z.path_valid & z.exo_valid[:, None]
            d.add(attention_stats(rec.q, rec.belief, ttc.scores(z), valid))
            d.collision_speeds.extend([rec.speed] * rec.collisions)
        d.episodes += 1
        d.steps += len(ep.records)
        if progress is not None:
            progress(job)
    return out


CHECK_ATTENTIONS = ("leader", "uniform", "ttc")


def replay_fit(checkpoint, chunk: int = 2000) -> dict:
    """The critic's fit to its own replay buffer (the data it trained on), oldest and newest fifths apart.

    ``checkpoint`` is a training run's ``last.pt`` (or its folder): exported and
    shipped checkpoints hold no buffer. Values in V-hat's units.
    """
    import torch

    from leader.learning.checkpoint import CheckpointError, load_checkpoint

    path = Path(checkpoint)
    if path.is_dir():
        path = path / "last.pt"
    tensors, meta = load_checkpoint(path)
    critic, scale = _critic_of(tensors, meta)
    if "replay.value" not in tensors:
        raise CheckpointError(path, "holds no replay buffer (an exported checkpoint?): pass a run's last.pt")
    size, cursor = int(meta["replay"]["replay.size"]), int(meta["replay"]["replay.cursor"])
    target = tensors["replay.value"][:size].numpy().astype(np.float64)
    preds = []
    with torch.no_grad():
        for i in range(0, size, chunk):
            sl = slice(i, min(i + chunk, size))
            v, _ = critic(tensors["replay.b"][sl].float(), tensors["replay.z"][sl].float(),
                          tensors["replay.q"][sl].float(), tensors["replay.h_critic"][sl].float())
            preds.append(v.numpy() * scale)
    pred = np.concatenate(preds).astype(np.float64)
    oldest_first = np.r_[cursor:size, 0:cursor] if size == len(tensors["replay.value"]) else np.arange(size)

    def fit(idx):
        err = pred[idx] - target[idx]
        return dict(samples=int(len(idx)), r2=float(1 - np.mean(err ** 2) / max(target[idx].var(), 1e-12)),
                    correlation=float(np.corrcoef(pred[idx], target[idx])[0, 1]), rmse=float(np.sqrt(np.mean(err ** 2))))

    fifth = max(size // 5, 1)
    return dict(checkpoint=str(path), updates=int(meta.get("updates", 0)),
                total_added=int(meta["replay"].get("replay.total_added", size)), vhat_mean=float(target.mean()),
                vhat_sd=float(target.std()), all=fit(np.arange(size)), oldest_fifth=fit(oldest_first[:fifth]),
                newest_fifth=fit(oldest_first[-fifth:]))


def _load_critic(checkpoint):
    from leader.learning.checkpoint import load_checkpoint
    from leader.learning.shipped import SHIPPED

    path = Path(checkpoint) if checkpoint else SHIPPED
    if path.is_dir():
        path = path / "last.pt"
    return _critic_of(*load_checkpoint(path))


def _critic_of(tensors, meta):
    """The critic of a checkpoint's tensors and metadata, and the scale V-hat was divided by."""
    from leader.learning.networks import Critic, NetConfig

    critic = Critic(NetConfig(**meta["net"]))
    critic.load_state_dict({k[len("critic."):]: v for k, v in tensors.items() if k.startswith("critic.")})
    return critic.eval(), float(meta.get("learner", {}).get("value_scale", 10.0))


def critic_check(jobs, checkpoint=None, every: int = 4, replans: int = 3, progress=None) -> dict:
    """The planner's V-hat and the critic's value for LEADER's, uniform and TTC's q at the same decisions.

    ``jobs`` are LEADER's protocol jobs. Returns the per-decision arrays
    ``planner`` (decisions x 3 x replans: V-hat of each of ``replans`` searches
    with fresh seeds) and ``critic`` (decisions x 3, in V-hat's units), the
    attentions in :data:`CHECK_ATTENTIONS` order, and their summaries.
    """
    import torch

    from leader.attention import TTCAttention, UniformAttention
    from leader.evaluation.protocol import job_episode
    from leader.learning.actors import joint_q, plan_with, with_behaviour_belief
    from leader.learning.encoding import encode_belief, encode_obs

    critic, scale = _load_critic(checkpoint)
    uniform, ttc = UniformAttention(), TTCAttention()
    planned, valued = [], []
    for job in jobs:
        ep = job_episode(job, job.steps)
        h = critic.initial_state()
        while not ep.done:
            rec = ep.step()
            z, b = rec.obs, rec.belief
            b_beh = rec.behaviour[0] if rec.behaviour is not None else None
            tb, tz = torch.from_numpy(encode_belief(b, z, b_beh))[None], torch.from_numpy(encode_obs(z))[None]
            real = joint_q(rec)
            if rec.t % every == 0:
                # A generator over behaviours too: the hand-made q's take the behaviour belief as their proposal.
                qs = [real, with_behaviour_belief(uniform(b, z), rec), with_behaviour_belief(ttc(b, z), rec)]
                with torch.no_grad():
                    valued.append([scale * float(critic(tb, tz, torch.from_numpy(np.asarray(q, np.float32))[None],
                                                        h)[0]) for q in qs])
                seeds = [np.random.SeedSequence([job.seed, rec.t, r]) for r in range(replans)]
                planned.append([[plan_with(ep.planner, rec, q, np.random.default_rng(s)).value for s in seeds]
                                for q in qs])
            with torch.no_grad():
                _, h = critic(tb, tz, torch.from_numpy(np.asarray(real, np.float32))[None], h)
        if progress is not None:
            progress(job)
    planned, valued = np.asarray(planned), np.asarray(valued)
    return dict(planner=planned, critic=valued, summary=critic_summary(planned, valued))


def critic_summary(replanned: np.ndarray, valued: np.ndarray) -> dict:
    """How well the critic's values (decisions x attentions) follow the planner's, levels and differences.

    ``replanned`` is decisions x attentions x replans. ``vhat_noise_share`` is
    the share of V-hat's variance (LEADER's q) that is search noise: the mean
    variance between replans of one decision over the variance of all of
    them. A critic cannot explain more than the rest (``1 - noise share``)
    of a single V-hat's variance.
    """
    def corr(a, b):
        return float(np.corrcoef(a, b)[0, 1]) if len(a) > 2 and np.std(a) > 0 and np.std(b) > 0 else None

    planned = replanned.mean(axis=2)
    lead = replanned[:, 0, :]
    noise = (float(lead.var(axis=1, ddof=1).mean() / max(lead.var(), 1e-12)) if replanned.shape[2] > 1
             else None)
    out = dict(decisions=int(len(planned)), attentions=list(CHECK_ATTENTIONS), replans=int(replanned.shape[2]),
               vhat_noise_share=noise,
               planner_mean=planned.mean(axis=0).tolist(), critic_mean=valued.mean(axis=0).tolist(),
               level_correlation=corr(planned[:, 0], valued[:, 0]),
               level_r2=float(1 - np.mean((planned[:, 0] - valued[:, 0]) ** 2) / max(np.var(planned[:, 0]), 1e-12)))
    for k, name in enumerate(CHECK_ATTENTIONS[1:], start=1):
        dp, dc = planned[:, 0] - planned[:, k], valued[:, 0] - valued[:, k]
        out[f"leader_minus_{name}"] = dict(
            planner_mean=float(dp.mean()), critic_mean=float(dc.mean()),
            planner_sd=float(dp.std()), critic_sd=float(dc.std()), correlation=corr(dp, dc),
            sign_agreement=float(np.mean(np.sign(dp) == np.sign(dc))),
            **difference_ceiling(replanned[:, 0, :] - replanned[:, k, :]))
    return out


def difference_ceiling(diff: np.ndarray) -> dict:
    """How much of a q-difference of V-hat any critic could predict: signal against search noise.

    ``diff`` is decisions x replans: V-hat(q_a) - V-hat(q_b) of one decision,
    each replan with its own random stream (shared by the two q's, as in the
    learner's counterfactual groups). A critic predicts at best the expected
    difference E[diff | decision]; one realisation adds the search's noise to
    it. With ``noise_var`` the mean variance between one decision's replans
    and ``signal_var`` the variance of the per-decision means less the noise
    left in a mean of R replans, the best critic's correlation with one
    realisation is sqrt(signal / (signal + noise)) (``ceiling_single``: what
    the learner's critic check measures against) and with a mean of R replans
    sqrt(signal / (signal + noise / R)) (``ceiling_mean``). None with fewer
    than two replans.
    """
    diff = np.asarray(diff, np.float64)
    if diff.ndim != 2:
        raise ValueError(f"diff must be decisions x replans, not of shape {diff.shape}")
    n, r = diff.shape
    if r < 2 or n < 2:
        return dict(noise_var=None, signal_var=None, ceiling_single=None, ceiling_mean=None)
    noise = float(diff.var(axis=1, ddof=1).mean())
    signal = max(float(diff.mean(axis=1).var(ddof=1)) - noise / r, 0.0)

    def ceiling(rest):
        return float(np.sqrt(signal / (signal + rest))) if signal + rest > 0 else None

    return dict(noise_var=noise, signal_var=signal, ceiling_single=ceiling(noise), ceiling_mean=ceiling(noise / r))


def write_json(path: Path, payload: dict) -> Path:
    """Write ``payload`` as indented JSON through a temporary file (a killed run leaves the old file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(payload, indent=2) + "\n")
    tmp.replace(path)
    return path


