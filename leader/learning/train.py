"""LEADER's minimax training (paper section 5), readable top to bottom.

Planner actors (:mod:`leader.learning.actors`) drive the closed loop with the
current generator G and send, per decision, (b, z, q, V-hat) with the GRU
states of G and of the critic C into a fixed-size replay buffer. The learner
fits C(b, z, q) to V-hat by mean squared error (eq. 8) and trains G to
minimise C(b, z, G(b, z, eps)) with C frozen (eq. 9). Warm-up: the first
``warmup_steps`` decisions are planned with uniform q and only the critic is
trained, while G's own q imitates DESPOT-TTC's (or b) on the replay states
(``warm_start``), so that the minimax game starts from a sensible attention.
The planner samples from ``(1 - mix) q_G + mix b`` (``NetConfig.mix``), so no
importance weight exceeds 1 / mix. Actors get fresh weights every
``weights_every`` learner updates.

Counterfactual decisions and the critic check (issue 12). At every
``counterfactual_every``-th decision the actors also plan the same (b, z) with
the same random numbers under other q's (uniform, TTC, G's q with fresh
noise, ...): extra critic samples at the real sample's state, in a buffer of
their own that each critic update draws as many rows from as from the
on-policy buffer (the generator and the warm start learn from the on-policy
states only). Every
``holdout_every``-th group of those is held out, each of its q's planned
``holdout_replans`` times (the mean is what the check reads: one search's
noise alone would cap any critic's correlation with it); every ``check_every``
updates the critic is checked on the newest ``check_groups`` of them
(:mod:`leader.learning.critic_check`: correlation and sign agreement of its
q-differences with the planner's, and its loss there), and with
``gate_generator`` the generator trains only while that check passes.

The closed-loop signal (``signal="rollout"``). V-hat points the wrong way on
the contested set (:mod:`leader.evaluation.alignment`). With this signal each
q of a counterfactual decision, the real one included, is scored by a fork of
the episode from the state before that decision, driven ``rollout_horizon``
decisions with that q first and G's attention after it
(:mod:`leader.learning.closed_loop_signal`); the critic fits the forks' cost
(minus their discounted return) on those rows alone, the held-out groups and
the critic check read the same cost, and G, lowering the critic as above,
raises the closed-loop return.

What V-hat means. The planner samples its K start states from q and weighs
them by p/q (self-normalised), so V-hat is an estimate of the value under the
belief b whatever q is; q changes which futures the K scenarios contain, not
what the estimate is meant to be. The critic therefore learns the planner's
*finite-sample* estimate as a function of q, and the generator looks for the
q whose scenarios make that estimate lowest: the dangerous intentions (the
variance argument of appendix A). With K = 5 the effect is large; with many
scenarios it would vanish.

Run folder (``--out``)::

    last.pt            full checkpoint: networks, optimisers, replay, counters, RNG states
    curves.csv         one row per finished episode: the paper's learning curves
    log.jsonl          one line per log interval: counters, losses, steps per second, actor lag
    config.json        the TrainConfig of the run
    tb/                TensorBoard: charts/* (curves, SPS), losses/*, critic_check/* and
                       attention/ess_share (the actors' per-agent IS sample share over contested agents)

    leader train --maps magic,meskel,highway --actors 2 --hours 2 --out runs/NAME
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch

from leader.despot import importance
from leader.driving.model import NUM_BEHAVIOURS
from leader.learning import actors as actors_mod
from leader.learning import critic_check
from leader.learning.checkpoint import COMMIT, CheckpointError, load_checkpoint, save_checkpoint, with_commit
from leader.learning.learner import WARM_STARTS, Learner, LearnerConfig
from leader.learning.networks import CRITICS, NetConfig
from leader.learning.replay import PAIR_FIELDS, ReplayBuffer
from leader.learning.run_config import RunConfig, out_field
from leader.learning.run_config import config_field as _f


@dataclass(frozen=True)
class TrainConfig(RunConfig):
    """Everything a training run takes; each field is a ``leader train`` option.

    The budget, seed, log and checkpoint cadence and ``resume`` are :class:`RunConfig`'s.
    """

    out: str = out_field("runs/leader")
    maps: str = _f("magic,meskel,highway", "comma-separated project scene names or scene files whose routes the "
                                                 "actors drive")
    split: str = _f("train", "which routes of the maps: train or test")
    crowd: str = _f("", "crowd settings merged onto every route's own, NAME=VALUE,... (sim2d.crowd.CrowdConfig "
                        "fields), or 'stress' for the evaluation's rare-event set (p_inattentive, p_cut_in, "
                        "p_nonyielding, p_cross = 0.3); empty: each route's own crowd")
    actors: int = _f(2, "planner actors", runtime=True)
    backend: str = _f("process", "actor backend: inprocess (deterministic), process (local processes) or ray",
                      runtime=True)
    ray_address: str | None = _f(None, "Ray cluster address (e.g. auto or ray://host:10001); implies "
                                       "--backend ray", runtime=True)
    trials: int = _f(50, "planner trial budget per decision (the actors plan with a fixed budget)")
    light_rollouts: bool = _f(False, "the actors' planners roll out a crowd whose agents avoid the ego but not "
                                     "each other (faster rollouts; the search tree keeps the full model)")
    max_episode_steps: int = _f(240, "episode length cap [decisions, 3 per second]")
    warmup_steps: int = _f(3000, "decisions planned with uniform attention while only the critic trains")
    updates_per_step: float = _f(1.0, "learner updates per planner decision collected")
    batch: int = _f(128, "samples per learner update")
    lr_critic: float = _f(3e-4, "Adam learning rate of the critic")
    lr_generator: float = _f(1e-4, "Adam learning rate of the generator (reference code: 1e-4)")
    value_scale: float = _f(10.0, "V-hat is divided by this before the critic fits it")
    buffer_size: int = _f(20000, "replay buffer capacity [samples]")
    hidden: int = _f(128, "width of every hidden layer and GRU state")
    generator_layers: int = _f(10, "fully connected layers before the generator's GRU (paper: 10)")
    critic_layers: int = _f(6, "fully connected layers before the critic's GRU (paper: 6)")
    noise_dim: int = _f(16, "size of the generator's noise eps")
    critic: str = _f("agents", "the critic's form: flat (the paper's: [b, z, q] through one network) or agents "
                               "(a state value plus one small network of each agent's q, shared by the slots)")
    pair_weight: float = _f(1.0, "weight of the critic's paired loss: its q-difference against the planner's "
                                 "between each counterfactual row and its real plan, same state and random "
                                 "numbers (0: off)")
    behaviours: bool = _f(False, "G attends over each agent's behaviour towards the ego (yields, inattentive, "
                                 "non-yielding) as well as its intention, the critic reads both, and the "
                                 "actors' planners draw both (see --crowd stress, where those behaviours are "
                                 "common)")
    tilt: float = _f(0.0, "above 0: G tilts the belief, q_G ∝ b exp(tilt tanh(head)) [nats], starting at q_G = b "
                          "and staying within a factor exp(2 tilt) of it (0: G's head gives q_G itself)")
    mix: float = _f(0.3, "share of the belief in the planner's attention, q = (1 - mix) q_G + mix b: every "
                         "weight p/q is at most 1/mix, every agent's IS sample share at least mix")
    warm_start: str = _f("ttc", "during warm-up also fit G's own q to this attention on the replay states: "
                                "ttc, belief or none")
    lr_warm_start: float | None = _f(1e-3, "Adam learning rate of the generator in the warm start's steps (at "
                                           "the game's 1e-4, 750 warm-up updates left G's q 0.46 nats from b)")
    warm_start_gated: bool = _f(True, "after warm-up, while the gate holds the generator back, go on fitting "
                                      "G's own q to the warm start (a generator the critic cannot yet train "
                                      "stays at its warm start, and closer to it)")
    counterfactual_every: int = _f(3, "plan every this many decisions of an episode again under other q's, "
                                      "from the same (b, z) and random numbers, for the critic (0: off)")
    counterfactual_q: str = _f("uniform,generator,ttc,resample",
                               "comma-separated alternative q's of a counterfactual decision: uniform, generator "
                               "(G's q, planned only in warm-up), ttc, resample (G's q with fresh noise), mix "
                               "(G's q half-way to uniform)")
    counterfactual_buffer: int = _f(20000, "capacity of the counterfactual samples' buffer [samples]")
    signal: str = _f("vhat", "what the critic fits and the generator descends: vhat (the paper's: the planner's "
                             "V-hat of each counterfactual q, and of the on-policy decisions) or rollout (the "
                             "closed-loop signal: each counterfactual decision's q's, the real one included, "
                             "scored by forks of the episode driven --rollout-horizon decisions; the critic "
                             "fits their cost, minus the return, and G lowers it; leader/learning/"
                             "closed_loop_signal.py)")
    rollout_horizon: int = _f(12, "with --signal rollout: decisions each fork drives (3 per second)")
    holdout_every: int = _f(10, "hold out every this many counterfactual decisions of an episode for the critic "
                                "check (never trained on; 0: none)")
    holdout_replans: int = _f(6, "searches per q of a held-out decision, the check reading their mean (the "
                                 "real plan's stream and streams of their own, shared by the decision's q's): "
                                 "the search's noise caps what any critic can reach, at 1 correlation 0.47 and "
                                 "sign 0.66, at 3 0.68 and 0.74, at 6 0.80 and 0.79 (measured on a run's logs, "
                                 "bench/critic_fit.py), under the gate's 0.5 and 0.75 below 6")
    check_every: int = _f(100, "learner updates between critic checks on the held-out decisions")
    check_groups: int = _f(500, "held-out decisions the critic check reads: room for this many with every "
                                "alternative planned, the newest kept")
    gate_generator: bool = _f(True, "train the generator only while the critic passes its check")
    gate_correlation: float = _f(0.5, "the check's least correlation of the critic's q-differences with the "
                                      "planner's")
    gate_sign: float = _f(0.75, "the check's least share of q-differences with the planner's sign")
    gate_min_groups: int = _f(20, "the check's least number of held-out decisions for a verdict")
    gate_ceiling_share: float = _f(0.6, "above 0: the check's least correlation is this share of its own "
                                        "ceiling, the best correlation any critic could reach with the "
                                        "held-out means given the search's noise (measured from the "
                                        "held-out replans), instead of --gate-correlation (0: the fixed one)")
    gate_min_ceiling: float = _f(0.2, "with --gate-ceiling-share: a ceiling under this fails the check (the "
                                      "held-out differences are mostly noise)")
    gate_min_z: float = _f(2.0, "the check's correlation must also lie this many standard errors above zero "
                                "(Fisher's z over the held-out pairs; 0: no such test)")
    gate_dead_band: float = _f(1.0, "held-out pairs whose planner difference is within this many standard "
                                    "errors of zero count in no sign share (0: only exact zeros)")
    chunk_steps: int = _f(10, "decisions per actor request (an actor gets new weights between requests)")
    weights_every: int = _f(50, "learner updates between weight refreshes sent to the actors")
    export: str | None = _f(None, "write the networks of --out's last checkpoint (no replay, no optimiser) "
                                  "to this file and exit", runtime=True)

    def __post_init__(self):
        super().__post_init__()
        if self.backend not in ("inprocess", "process", "ray"):
            raise ValueError(f"backend must be inprocess, process or ray, not {self.backend!r}")
        if self.critic not in CRITICS:
            raise ValueError(f"critic must be one of {', '.join(CRITICS)}, not {self.critic!r}")
        if not 0.0 <= self.pair_weight < float("inf"):
            raise ValueError(f"pair_weight must be finite and non-negative, not {self.pair_weight}")
        if self.warm_start not in WARM_STARTS:
            raise ValueError(f"warm_start must be one of {', '.join(WARM_STARTS)}, not {self.warm_start!r}")
        if self.split not in ("train", "test"):
            raise ValueError("split must be train or test")
        if not self.map_names:
            raise ValueError("maps must name at least one scene")
        self.crowd_overrides  # a bad --crowd fails here, naming the item
        for name in ("actors", "trials", "max_episode_steps", "batch", "buffer_size", "chunk_steps",
                     "weights_every", "counterfactual_buffer", "check_every", "check_groups"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1")
        for name in ("warmup_steps", "counterfactual_every", "holdout_every"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be non-negative")
        if not 0.0 <= self.mix <= 1.0:
            raise ValueError(f"mix must lie in [0, 1], not {self.mix}")
        if not self.updates_per_step >= 0:
            raise ValueError(f"updates_per_step must be non-negative, not {self.updates_per_step}")
        unknown = [a for a in self.alternatives if a not in actors_mod.ALTERNATIVES]
        if unknown or (self.counterfactual_every and not self.alternatives):
            raise ValueError(f"counterfactual_q must name one or more of {', '.join(actors_mod.ALTERNATIVES)}, "
                             f"not {self.counterfactual_q!r}")
        if self.holdout_replans < 1:
            raise ValueError(f"holdout_replans must be at least 1, not {self.holdout_replans}")
        if self.signal not in actors_mod.SIGNALS:
            raise ValueError(f"signal must be one of {', '.join(actors_mod.SIGNALS)}, not {self.signal!r}")
        if self.rollout_horizon < 1:
            raise ValueError(f"rollout_horizon must be at least 1 decision, not {self.rollout_horizon}")
        if self.signal == "rollout" and not self.counterfactual_every:
            raise ValueError("signal rollout scores the counterfactual decisions: counterfactual_every must be "
                             "above 0")
        if self.gate_generator and not (self.counterfactual_every and self.holdout_every):
            raise ValueError("gate_generator needs held-out counterfactual decisions: counterfactual_every and "
                             "holdout_every above 0 (or --no-gate-generator)")
        self.gate()

    @property
    def alternatives(self) -> tuple[str, ...]:
        return tuple(m.strip() for m in self.counterfactual_q.split(",") if m.strip())

    def gate(self) -> critic_check.GateConfig:
        return critic_check.GateConfig(min_correlation=self.gate_correlation, min_sign=self.gate_sign,
                                       min_groups=self.gate_min_groups, ceiling_share=self.gate_ceiling_share,
                                       min_ceiling=self.gate_min_ceiling, dead_band=self.gate_dead_band,
                                       min_z=self.gate_min_z)

    @property
    def map_names(self) -> tuple[str, ...]:
        return tuple(m.strip() for m in self.maps.split(",") if m.strip())

    @property
    def crowd_overrides(self) -> tuple[tuple[str, float], ...]:
        """``crowd`` as sorted (name, value) pairs, merged onto every route's crowd table."""
        from sim2d.crowd import parse_overrides

        return tuple(sorted(parse_overrides(self.crowd, "--crowd").items()))

    @property
    def actor_backend(self) -> str:
        return "ray" if self.ray_address else self.backend

    def net(self, num_slots: int = 20, num_intentions: int = 6) -> NetConfig:
        return NetConfig(num_slots=num_slots, num_intentions=num_intentions, hidden=self.hidden,
                         noise_dim=self.noise_dim, generator_layers=self.generator_layers,
                         critic_layers=self.critic_layers, mix=self.mix,
                         num_behaviours=NUM_BEHAVIOURS if self.behaviours else 0, tilt=self.tilt,
                         critic=self.critic)

    def learner(self) -> LearnerConfig:
        return LearnerConfig(lr_critic=self.lr_critic, lr_generator=self.lr_generator, batch=self.batch,
                             value_scale=self.value_scale, warm_start=self.warm_start,
                             lr_warm_start=self.lr_warm_start, pair_weight=self.pair_weight,
                             critic_on_replay=self.signal == "vhat")


LEGACY = dict(mix=0.0, warm_start="none", counterfactual_every=0, gate_generator=False, holdout_replans=1, crowd="",
              light_rollouts=False, behaviours=False, lr_warm_start=None,
              warm_start_gated=False, tilt=0.0, critic="flat", pair_weight=0.0, signal="vhat", rollout_horizon=12,
              gate_ceiling_share=0.0, gate_dead_band=0.0, gate_min_z=0.0)
"""For each field that runs saved before it existed lack: what those runs did. A resumed run's
config.json takes its missing fields from here (the other fields of an old run are all saved, or,
like holdout_every, do nothing without one of these), so an old run resumes doing what it did."""
BEFORE_COUNTERFACTUALS = {k: LEGACY[k] for k in ("counterfactual_every", "gate_generator")}
"""The part of :data:`LEGACY` for runs saved before counterfactual decisions and the gate existed."""


RUNTIME_FIELDS = tuple(f.name for f in fields(TrainConfig) if f.metadata["runtime"])
CURVE_COLUMNS = ("episode", "env_steps", "updates", "wall_s", "phase", "actor", "actor_episode", "map", "route",
                 "seed", "version", "steps", "reward", "collisions", "collisions_per_1000_steps", "mean_speed",
                 "distance_m", "smoothness")
CHECKPOINT = "last.pt"


def resolve_config(given: dict, config_class=None, legacy: dict | None = None):
    """The config of a run from the options given on the command line.

    A new run: the defaults with ``given`` applied. ``resume``: the run's saved
    config (``out/config.json``), with only the runtime fields (budget, actors,
    logging) taken from ``given``; any other field given with a different value
    is an error.

    Args:
        given: the options typed, by field name.
        config_class: the run's config dataclass (default :class:`TrainConfig`), with fields
            ``out``, ``resume`` and optionally ``export``, and a ``runtime`` flag in every field's metadata.
        legacy: for fields a saved run lacks, what it did (default :data:`LEGACY` for ``TrainConfig``).
    """
    config_class = config_class or TrainConfig
    if legacy is None:
        legacy = LEGACY if config_class is TrainConfig else {}
    if not given.get("resume") or given.get("export"):
        return config_class(**given)
    runtime = tuple(f.name for f in fields(config_class) if f.metadata["runtime"])
    out = Path(given.get("out", config_class.out))
    path = out / "config.json"
    if not path.is_file():
        raise CheckpointError(path, "no run to resume here (no config.json)")
    saved = json.loads(path.read_text())
    known = {f.name for f in fields(config_class)}
    saved = {**legacy, **{k: v for k, v in saved.items() if k in known}}
    clash = {k: (saved[k], v) for k, v in given.items() if k not in runtime and k in saved and saved[k] != v}
    if clash:
        text = ", ".join(f"{k}: run has {a!r}, given {b!r}" for k, (a, b) in clash.items())
        raise ValueError(f"--resume keeps the run's settings; these differ: {text}")
    return config_class(**{**saved, **{k: v for k, v in given.items() if k in runtime}})


class TrainLog:
    """The run's logs: curves.csv, log.jsonl and TensorBoard, resumable at an episode count."""

    def __init__(self, out: Path, episodes: int, env_steps: int, resume: bool):
        from torch.utils.tensorboard import SummaryWriter

        self.curves_path = out / "curves.csv"
        self.log_path = out / "log.jsonl"
        if resume:
            # Rows written after the checkpoint by the killed run are dropped: the resumed run redoes them.
            self._truncate_csv(episodes)
            self._truncate_jsonl(env_steps)
        else:
            self.curves_path.unlink(missing_ok=True)
            self.log_path.unlink(missing_ok=True)
        new = not self.curves_path.exists()
        self._curves = open(self.curves_path, "a", newline="")
        self._csv = csv.DictWriter(self._curves, CURVE_COLUMNS, extrasaction="ignore")
        if new:
            self._csv.writeheader()
        self._log = open(self.log_path, "a")
        self.writer = SummaryWriter(str(out / "tb"), purge_step=env_steps if resume else None)

    def _truncate_csv(self, episodes: int) -> None:
        if not self.curves_path.exists():
            return
        with open(self.curves_path, newline="") as f:
            rows = [r for r in csv.DictReader(f) if int(r["episode"]) <= episodes]
        with open(self.curves_path, "w", newline="") as f:
            w = csv.DictWriter(f, CURVE_COLUMNS, extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)

    def _truncate_jsonl(self, env_steps: int) -> None:
        if not self.log_path.exists():
            return
        keep = []
        for line in self.log_path.read_text().splitlines():
            try:
                if json.loads(line)["env_steps"] <= env_steps:
                    keep.append(line)
            except (ValueError, KeyError):
                pass
        self.log_path.write_text("".join(k + "\n" for k in keep))

    def episode(self, row: dict) -> None:
        self._csv.writerow(row)
        self._curves.flush()
        step = row["env_steps"]
        self.writer.add_scalar("charts/episodic_return", row["reward"], step)
        self.writer.add_scalar("charts/collision_rate", row["collisions_per_1000_steps"], step)
        self.writer.add_scalar("charts/mean_speed", row["mean_speed"], step)
        self.writer.add_scalar("charts/episodic_length", row["steps"], step)

    def interval(self, row: dict) -> None:
        self._log.write(json.dumps(row) + "\n")
        self._log.flush()
        step = row["env_steps"]
        for k in ("critic_loss", "pair_loss", "generator_loss", "warm_start_loss"):
            if row.get(k) is not None:
                self.writer.add_scalar(f"losses/{k}", row[k], step)
        if row.get("ess_share") is not None:
            self.writer.add_scalar("attention/ess_share", row["ess_share"], step)
        for k in ("sps", "updates_per_second", "recent_reward", "recent_collision_rate", "recent_mean_speed",
                  "actor_lag", "plans_per_second", "plans_per_decision", "counterfactual_time_share"):
            if row.get(k) is not None:
                self.writer.add_scalar(f"charts/{k}", row[k], step)

    def critic_check(self, result: dict, step: int) -> None:
        """TensorBoard scalars of one critic check (``critic_check/*``) at decision count ``step``."""
        for k in ("corr", "sign", "groups", "val_loss", "passes", "ceiling", "needed_corr", "signed_pairs"):
            if result.get(k) is not None:
                self.writer.add_scalar(f"critic_check/{k}", float(result[k]), step)

    def close(self) -> None:
        self._curves.close()
        self._log.close()
        self.writer.close()


def _mean(xs):
    return float(np.mean(xs)) if len(xs) else None


def _ess_shares(samples: dict[str, np.ndarray], net: NetConfig) -> np.ndarray:
    """The per-agent IS sample shares ``1 / sum_theta b^2 / q`` of the samples' q for their b, over the
    contested agents (two or more valid intentions, as ``leader.evaluation.diagnostics`` counts them)."""
    m = net.num_intentions
    mask = samples["mask"][..., :m]
    b = samples["b"][:, : net.num_slots * m].reshape(mask.shape)
    q = samples["q"][..., :m]
    contested = mask.sum(axis=-1) >= 2
    return importance.ess_share(np.where(mask, b, 0.0)[contested], np.where(mask, q, 0.0)[contested])


def export_checkpoint(src: str | Path, dst: str | Path) -> Path:
    """The networks and metadata of a run's checkpoint, without replay or optimiser state (small)."""
    src = Path(src)
    if src.is_dir():
        src = src / CHECKPOINT
    tensors, meta = load_checkpoint(src)
    keep = {k: v for k, v in tensors.items() if k.startswith(("generator.", "critic."))}
    if not any(k.startswith("generator.") for k in keep):
        raise CheckpointError(src, "no generator weights")
    small = {k: meta[k] for k in ("net", "learner", "updates", "counters", "config", COMMIT, "commits") if k in meta}
    small["exported_from"] = str(src)
    return save_checkpoint(dst, keep, small)


def train(config: TrainConfig, print_fn=print) -> dict:
    """Run (or resume) training; returns the final counters."""
    if config.export:
        path = export_checkpoint(config.out, config.export)
        print_fn(f"exported {Path(config.out) / CHECKPOINT} -> {path} ({path.stat().st_size / 1e6:.2f} MB)")
        return {}
    return Trainer(config, print_fn).run()


class Trainer:
    """One training run: actors collect, the learner updates, the run folder records.

    :meth:`run` repeats four steps until the budget is spent: :meth:`submit`
    requests to idle actors, :meth:`poll` their results into the replay
    buffer, :meth:`learn` from it, then :meth:`log` and :meth:`checkpoint`
    when they are due. The in-process backend is deterministic: it checkpoints
    only at episode boundaries and finishes its episodes before it stops, so
    that a resumed run repeats an uninterrupted one.
    """

    def __init__(self, config: TrainConfig, print_fn=print):
        self.config = config
        self.print_fn = print_fn
        self.out = Path(config.out)
        self.out.mkdir(parents=True, exist_ok=True)
        torch.set_num_threads(1)

        # Seeding: one root for the networks (Learner), the replay sampling, and the episodes (actors).
        net = config.net()
        self.learner = Learner(net, config.learner(), seed=config.seed)
        self.replay = ReplayBuffer(config.buffer_size, net.b_dim, net.z_dim, net.num_slots, net.q_width,
                                   net.hidden)
        self.replay_rng = np.random.default_rng(np.random.SeedSequence([config.seed, 7]))
        # The counterfactual samples (trained on, with their real plan for the paired loss) and the held-out
        # groups (only checked), when on; without q_ttc, since the warm start learns from the on-policy states
        # alone (theirs repeat those).
        counterfactual = config.counterfactual_every > 0
        self.cf_replay = (ReplayBuffer(config.counterfactual_buffer, net.b_dim, net.z_dim, net.num_slots,
                                       net.q_width, net.hidden, prefix="cf_replay", optional=PAIR_FIELDS)
                          if counterfactual else None)
        self.heldout = (ReplayBuffer(config.check_groups * (1 + len(config.alternatives)), net.b_dim, net.z_dim,
                                     net.num_slots, net.q_width, net.hidden, prefix="heldout", grouped=True,
                                     optional=("diff_var",))
                        if counterfactual and config.holdout_every else None)
        self.counters = dict(env_steps=0, episodes=0, updates=0, version=0, train_seconds=0.0,
                             actor_episodes=[0] * config.actors, plans=0, heldout_groups=0, critic_check=None)
        self.previous_meta = None  # the metadata of the checkpoint a resumed run continues
        saved_actor_weights = self._restore() if config.resume else None
        (self.out / "config.json").write_text(json.dumps(asdict(config), indent=1, sort_keys=True))

        self.log_files = TrainLog(self.out, self.counters["episodes"], self.counters["env_steps"], config.resume)
        spec = actors_mod.ActorSpec(maps=config.map_names, split=config.split, trials=config.trials,
                                    max_episode_steps=config.max_episode_steps, net=net, seed=config.seed,
                                    counterfactual_every=config.counterfactual_every,
                                    alternatives=config.alternatives, holdout_every=config.holdout_every,
                                    holdout_replans=config.holdout_replans, crowd=config.crowd_overrides,
                                    light_rollouts=config.light_rollouts, signal=config.signal,
                                    rollout_horizon=config.rollout_horizon)
        self.deterministic = config.actor_backend == "inprocess"
        self.backend = actors_mod.make_actors(config.actor_backend, spec, config.actors,
                                              self.counters["actor_episodes"], config.ray_address)

        self.start = time.perf_counter()
        self.train_seconds0 = self.counters["train_seconds"]
        self.deadline = self.start + config.hours * 3600.0
        self.last_checkpoint = self.last_log = self.start
        self.last_checkpoint_steps = self.counters["env_steps"]
        self.log_steps, self.log_updates = self.counters["env_steps"], self.counters["updates"]
        self.recent: list[dict] = []
        self.losses: dict[str, list[float]] = {"critic_loss": [], "pair_loss": [], "generator_loss": [],
                                               "warm_start_loss": []}
        self.ess: list[np.ndarray] = []
        """Per result since the last log line: the per-agent IS sample shares of the q the actors planned with."""
        self.lags: list[int] = []
        """Per result since the last log line: weight versions the actor was behind the learner."""
        self.log_plans = self.counters["plans"]
        self.plan_seconds = [0.0, 0.0]
        """Since the last log line: the actors' planning time, and the part of it spent on alternatives [s]."""
        # The weights the actors plan with (up to weights_every updates behind the learner's).
        self.current = saved_actor_weights or self._weights()
        self.sent_version = [-1] * config.actors
        self.in_flight = [0] * config.actors
        self.at_boundary = [True] * config.actors
        self.max_in_flight = 1 if self.deterministic else 2

    def _restore(self) -> dict[str, np.ndarray] | None:
        """Load the run's checkpoint; the actors' weights saved with it, if any."""
        path = self.out / CHECKPOINT
        tensors, meta = load_checkpoint(path)
        self.previous_meta = meta
        self.learner.load(tensors, meta, str(path))
        try:
            self.replay.load_state_dict({k: v.numpy() if hasattr(v, "numpy") else v for k, v in tensors.items()
                                         if k.startswith("replay.")} | {k: meta["replay"][k] for k in meta["replay"]})
        except (KeyError, ValueError) as exc:
            raise CheckpointError(path, f"replay buffer does not fit: {exc}") from None
        for buffer in (self.cf_replay, self.heldout):
            if buffer is None:
                continue
            if buffer.prefix not in meta:
                raise CheckpointError(path, f"it was saved without the {buffer.prefix} buffer that "
                                            "counterfactual decisions need")
            try:
                buffer.load_state_dict({k: v.numpy() for k, v in tensors.items()
                                        if k.startswith(buffer.prefix + ".")} | meta[buffer.prefix])
            except (KeyError, ValueError) as exc:
                raise CheckpointError(path, f"{buffer.prefix} buffer does not fit: {exc}") from None
        self.replay_rng.bit_generator.state = meta["replay_rng"]
        counters = self.counters
        counters.update(meta["counters"])
        done = list(counters["actor_episodes"])
        # A resumed run may have more or fewer actors; new ones start at episode 0 of their own stream.
        counters["actor_episodes"] = (done + [0] * self.config.actors)[: max(self.config.actors, len(done))]
        prefix = "actor_weights."
        return {k[len(prefix):]: v.numpy() for k, v in tensors.items() if k.startswith(prefix)} or None

    def run(self) -> dict:
        """Train until the time or step budget is spent; the final counters.

        Ctrl-C (SIGINT) stops the run as its budget would: the learner's state
        goes to a last checkpoint where one may be taken now (always with actor
        processes; with the in-process backend only between episodes, else the
        previous checkpoint stands), the decisions still in flight are dropped
        (they were never counted), and the counters come back with
        ``interrupted`` set. ``--resume`` goes on from that checkpoint.
        """
        try:
            try:
                self._loop()
            except KeyboardInterrupt:
                self.log()
                saved = self._at_boundary()
                if saved:
                    self.checkpoint()
                self.print_fn(f"interrupted: {'checkpoint written to' if saved else 'the last checkpoint stands in'} "
                              f"{self.out / 'last.pt'}; continue with --resume")
                return dict(self.counters, interrupted=True)
        finally:
            self.backend.close()
            self.log_files.close()
        return dict(self.counters)

    def _loop(self) -> None:
        while True:
            self.submit()
            if not any(self.in_flight):
                break
            self.poll()
            self.learn()
            now = time.perf_counter()
            if now - self.last_log >= self.config.log_seconds:
                self.log()
            if self._checkpoint_due(now) and self._at_boundary():
                self.checkpoint()
                self.last_checkpoint, self.last_checkpoint_steps = now, self.counters["env_steps"]
        self.log()
        if self._at_boundary():
            self.checkpoint()

    def _stopping(self) -> bool:
        total = self.config.total_steps
        return time.perf_counter() >= self.deadline or (0 < total <= self.counters["env_steps"])

    def _at_boundary(self) -> bool:
        """Whether a checkpoint may be taken now (the in-process backend: every actor between episodes)."""
        return not self.deterministic or all(self.at_boundary)

    def _checkpoint_due(self, now: float) -> bool:
        config = self.config
        steps = self.counters["env_steps"] - self.last_checkpoint_steps
        return (now - self.last_checkpoint >= config.checkpoint_minutes * 60.0
                or bool(config.checkpoint_steps and steps >= config.checkpoint_steps))

    def submit(self) -> None:
        """Keep every actor's requests in flight; once stopping, only finish the in-process episodes."""
        stopping = self._stopping()
        for i in range(self.config.actors):
            if not stopping or (self.deterministic and not self.at_boundary[i] and not self.in_flight[i]):
                while self.in_flight[i] < self.max_in_flight:
                    self._submit_one(i)

    def _submit_one(self, i: int) -> None:
        version = self.counters["version"]
        fresh = self.sent_version[i] != version
        self.backend.submit(i, num_steps=self.config.chunk_steps,
                            warmup=self.counters["env_steps"] < self.config.warmup_steps,
                            weights=self.current if fresh else None, version=version if fresh else None)
        self.sent_version[i] = version
        self.in_flight[i] += 1

    def poll(self) -> None:
        """Finished requests: their samples into the replay buffer, their episodes into the curves."""
        counters = self.counters
        for res in self.backend.poll(timeout=1.0):
            self.in_flight[res.actor] -= 1
            self.at_boundary[res.actor] = res.at_boundary
            self.lags.append(counters["version"] - res.version)
            if res.steps:
                self.replay.add_batch(res.samples)
                self.ess.append(_ess_shares(res.samples, self.learner.net_config))
            self._add_counterfactuals(res)
            counters["env_steps"] += res.steps
            for ep in res.episodes:
                counters["episodes"] += 1
                counters["actor_episodes"][res.actor] = ep["actor_episode"] + 1
                row = dict(ep, episode=counters["episodes"], env_steps=counters["env_steps"],
                           updates=counters["updates"],
                           wall_s=self.train_seconds0 + time.perf_counter() - self.start)
                self.log_files.episode(row)
                self.recent.append(row)
        del self.recent[:-100]

    def _add_counterfactuals(self, res: actors_mod.ActorResult) -> None:
        """A result's alternatives into their buffer, its held-out groups (numbered run-wide) into theirs."""
        counters = self.counters
        counters["plans"] += res.plans
        self.plan_seconds[0] += res.plan_seconds
        self.plan_seconds[1] += res.counterfactual_seconds
        if self.cf_replay is not None and len(res.counterfactual.get("value", ())):
            self.cf_replay.add_batch(res.counterfactual)
        held = res.heldout
        if self.heldout is not None and len(held.get("value", ())):
            self.heldout.add_batch(dict(held, group=held["group"] + counters["heldout_groups"]))
            counters["heldout_groups"] += int(held["group"].max()) + 1

    def check_critic(self) -> dict:
        """The critic check on the newest held-out groups: groups, pairs, corr, sign, val_loss, passes."""
        rows = self.heldout.rows()
        values, val_loss = self.learner.critic_values(rows)
        config = self.config
        # rows of an older checkpoint have no diff_var (zero-filled): those give no ceiling
        diff_var = rows["diff_var"] if config.holdout_replans > 1 and np.any(rows["diff_var"] > 0) else None
        result = critic_check.check(values, rows["value"], rows["group"], rows["real"], diff_var,
                                    config.holdout_replans, config.gate_dead_band)
        result.update(val_loss=val_loss, updates=self.counters["updates"],
                      needed_corr=critic_check.needed_correlation(result, config.gate()),
                      passes=critic_check.passes(result, config.gate()))
        return result

    def _generator_trains(self) -> bool:
        """Past warm-up, and, with gate_generator, while the last critic check passed."""
        config, counters = self.config, self.counters
        if counters["env_steps"] < config.warmup_steps:
            return False
        return not config.gate_generator or bool((counters["critic_check"] or {}).get("passes"))

    def learn(self) -> None:
        """Learner updates up to updates_per_step per decision collected; in parallel runs at most half a
        second at a time, so that the actors are kept busy."""
        config, counters = self.config, self.counters
        t_budget = time.perf_counter() + (math.inf if self.deterministic else 0.5)
        target = int(config.updates_per_step * counters["env_steps"])
        # the closed-loop signal's critic fits the counterfactual rows alone: none yet, no update
        ready = config.signal == "vhat" or (self.cf_replay is not None and len(self.cf_replay) > 0)
        while (ready and counters["updates"] < target and len(self.replay) >= min(config.batch, config.buffer_size)
               and time.perf_counter() < t_budget):
            batch = self.replay.sample(config.batch, self.replay_rng)
            extra = (self.cf_replay.sample(config.batch, self.replay_rng)
                     if self.cf_replay is not None and len(self.cf_replay) else None)
            trains = self._generator_trains()
            # The warm start's steps: in warm-up, and after it while the gate holds G back (warm_start_gated).
            warm = counters["env_steps"] < config.warmup_steps or (config.warm_start_gated and not trains)
            result = self.learner.update(batch, train_generator=trains, critic_extra=extra, warm_up=warm)
            counters["updates"] = self.learner.updates
            if self.heldout is not None and len(self.heldout) and counters["updates"] % config.check_every == 0:
                counters["critic_check"] = self.check_critic()
                self.log_files.critic_check(counters["critic_check"], counters["env_steps"])
            for k, v in result.items():
                self.losses[k].append(v)
            if counters["updates"] % config.weights_every == 0:
                counters["version"] += 1
                self.current = self._weights()
        counters["train_seconds"] = self.train_seconds0 + time.perf_counter() - self.start

    def _weights(self) -> dict[str, np.ndarray]:
        learner = self.learner
        return {f"{name}.{k}": v.detach().cpu().numpy().copy()
                for name, module in (("generator", learner.generator), ("critic", learner.critic))
                for k, v in module.state_dict().items()}

    def log(self) -> None:
        """A log.jsonl row and TensorBoard scalars since the last one, and a progress line unless quiet."""
        counters, config = self.counters, self.config
        now = time.perf_counter()
        dt = max(now - self.last_log, 1e-9)
        recent = self.recent[-20:]
        row = dict(env_steps=counters["env_steps"], episodes=counters["episodes"], updates=counters["updates"],
                   wall_s=round(counters["train_seconds"], 1), buffer=len(self.replay),
                   phase="warmup" if counters["env_steps"] < config.warmup_steps else "learned",
                   sps=(counters["env_steps"] - self.log_steps) / dt,
                   updates_per_second=(counters["updates"] - self.log_updates) / dt,
                   critic_loss=_mean(self.losses["critic_loss"]), generator_loss=_mean(self.losses["generator_loss"]),
                   recent_reward=_mean([r["reward"] for r in recent]),
                   recent_collision_rate=_mean([r["collisions_per_1000_steps"] for r in recent]),
                   recent_mean_speed=_mean([r["mean_speed"] for r in recent]),
                   actor_lag=_mean(self.lags),
                   warm_start_loss=_mean(self.losses["warm_start_loss"]), pair_loss=_mean(self.losses["pair_loss"]),
                   ess_share=_mean(np.concatenate(self.ess)) if self.ess else None,
                   plans_per_second=(counters["plans"] - self.log_plans) / dt,
                   plans_per_decision=((counters["plans"] - self.log_plans) / (counters["env_steps"] - self.log_steps)
                                       if counters["env_steps"] > self.log_steps else None),
                   counterfactual_time_share=(self.plan_seconds[1] / self.plan_seconds[0]
                                              if self.plan_seconds[0] > 0 else None),
                   critic_check=counters["critic_check"], generator_gated=(
                       config.gate_generator and counters["env_steps"] >= config.warmup_steps
                       and not self._generator_trains()))
        self.log_files.interval(row)
        if not config.quiet:
            def fmt(v, p=".3g"):
                return "-" if v is None else format(v, p)
            self.print_fn(f"[{row['wall_s'] / 60:6.1f} min] steps {row['env_steps']:>7} eps {row['episodes']:>5} "
                          f"upd {row['updates']:>7} buf {row['buffer']:>6} {row['phase']:<7} "
                          f"Lc {fmt(row['critic_loss'])} Lg {fmt(row['generator_loss'])} "
                          f"R {fmt(row['recent_reward'])} col/1k {fmt(row['recent_collision_rate'])} "
                          f"v {fmt(row['recent_mean_speed'])} sps {row['sps']:.1f} "
                          f"ups {row['updates_per_second']:.1f}{self._check_text(row)}")
        for values in (*self.losses.values(), self.lags, self.ess):
            values.clear()
        self.last_log, self.log_steps, self.log_updates = now, counters["env_steps"], counters["updates"]
        self.log_plans, self.plan_seconds = counters["plans"], [0.0, 0.0]

    @staticmethod
    def _check_text(row: dict) -> str:
        """The progress line's tail: plans per decision and the last critic check, where there are any."""
        out = "" if row["plans_per_decision"] is None else f" plans/dec {row['plans_per_decision']:.2f}"
        check = row["critic_check"]
        if check:
            def fmt(v):
                return "-" if v is None else f"{v:.2f}"
            out += (f" check corr {fmt(check['corr'])} (needs {fmt(check.get('needed_corr'))} of ceiling "
                    f"{fmt(check.get('ceiling'))}) sign {fmt(check['sign'])} n {check['groups']} "
                    f"Lval {fmt(check['val_loss'])} {'pass' if check['passes'] else 'fail'}")
        return out

    def checkpoint(self) -> None:
        """Write last.pt: networks, optimisers, replay, counters, RNG states and the actors' weights."""
        tensors = self.learner.tensors()
        meta = self.learner.meta()
        for buffer in (self.replay, self.cf_replay, self.heldout):
            if buffer is not None:
                rs = buffer.state_dict()
                tensors.update({k: v for k, v in rs.items() if isinstance(v, np.ndarray)})
                meta[buffer.prefix] = {k: v for k, v in rs.items() if not isinstance(v, np.ndarray)}
        tensors.update({f"actor_weights.{k}": v for k, v in self.current.items()})
        meta.update(counters=self.counters, config=asdict(self.config), replay_rng=self.replay_rng.bit_generator.state)
        save_checkpoint(self.out / CHECKPOINT, tensors, with_commit(meta, self.previous_meta))
