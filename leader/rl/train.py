"""``leader train-rl``: the RL baselines trained on the driving environment, with the logs of ``leader train``.

One :class:`leader.rl.env.DriveEnv` per map (continuous actions, a route of
the split drawn per episode) in one vector environment, and the algorithm's
learner (:func:`leader.rl.esac.make_esac`, :func:`leader.rl.smbpo.make_smbpo`). Randomness: ``seed`` seeds the
networks, the replay sampling and every map's episodes (SB3 gives env i the
seed ``seed + i``; each later episode's seed comes from that env's
generator).

Run folder (``--out``), as ``leader train``'s (:class:`leader.learning.train.TrainLog`)::

    last.pt        full checkpoint, written atomically: networks, optimisers, the replay's filled part,
                   counters (torch.load(weights_only=True) reads it; no code runs on loading)
    curves.csv     one row per finished episode (the columns of leader train's learning curves)
    log.jsonl      one line per log interval: counters, losses, steps per second, the interval's mean speed
                   (``interval_mean_speed``, over every environment step of the interval), ESAC's abort
                   share and mean pessimistic value of the proposed actions, SMBPO's C and its bound
                   and its classifier's rates (:data:`SMBPO_LOSSES`)
    model_fits.jsonl  smbpo: one line per model fit: C, the paper's bound of C, the reward range, the
                   classifier's false-positive rate on real transitions (held out and fitted), the reward
                   model's error and spread on real safe transitions (:meth:`leader.rl.smbpo.SMBPO.reward_model_check`)
    config.json    the RLConfig of the run
    tb/            TensorBoard: charts/episodic_return, charts/collision_rate, charts/mean_speed,
                   charts/episodic_length per episode; losses/*, charts/sps, charts/abort_share, ... per interval

A resumed run (``--resume``) continues the counters, networks, optimisers and
replay of ``last.pt``; episodes that were running when the run stopped are
started afresh.

``--export FILE`` writes what evaluation needs of ``last.pt`` and nothing else
(:func:`export_policy`: the actor, for ESAC with its abort the ensemble's
critics, and the metadata; :data:`POLICY_FORMAT`): megabytes (8.3 for an
ESAC run with the default networks) instead of the replay's hundreds;
``leader eval --rl-checkpoint esac=FILE`` and
:func:`leader.rl.policy.load_policy` read either file.

    leader train-rl --algo esac --maps magic,meskel,highway --hours 2 --out runs/esac
    leader train-rl --algo smbpo --maps magic,meskel,highway --hours 2 --out runs/smbpo
    leader train-rl --algo sac --maps magic,meskel,highway --hours 2 --out runs/sac
    leader train-rl --out runs/esac --export esac.pt
"""

from __future__ import annotations

import json
import time
from collections import deque
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch

from leader.driving.loop import DriveConfig
from leader.learning import train as leader_train
from leader.learning.checkpoint import CheckpointError, atomic_save, read_payload, with_commit
from leader.learning.run_config import RunConfig, out_field
from leader.learning.run_config import config_field as _f
from leader.metrics import episode_metrics

ALGOS = ("esac", "smbpo", "sac")
CHECKPOINT = "last.pt"
FORMAT = "leader-rl-checkpoint-v1"
POLICY_FORMAT = "leader-rl-policy-v1"
"""An exported policy (:func:`export_policy`): the networks evaluation uses and the run's metadata."""
EXPORTED_META = ("counters", "config", "num_timesteps", "n_updates", "episode_num", "aborts", "decisions", "commit",
                 "commits")
SMBPO_LOSSES = ("model_nll", "unsafe_loss", "penalty_c", "penalty_bound", "imagined_unsafe_share",
                "heldout_false_positive_rate", "heldout_true_positive_rate", "fit_false_positive_rate",
                "fit_true_positive_rate", "fit_collision_share", "reward_error_safe", "reward_std_safe",
                "reward_positive_safe", "imagined_reward_std")
"""What SMBPO logs beyond SAC (log.jsonl columns and TensorBoard ``losses/`` tags, where present)."""
REPLAY_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


@dataclass(frozen=True)
class RLConfig(RunConfig):
    """Everything an RL training run takes; each field is a ``leader train-rl`` option.

    The budget, seed, log and checkpoint cadence and ``resume`` are :class:`RunConfig`'s.
    """

    out: str = out_field("runs/esac")
    algo: str = _f("esac", "the algorithm: esac, smbpo, or sac (plain SAC: ESAC's learner with SAC's two "
                           "critics and no abort)")
    maps: str = _f("magic,meskel,highway", "comma-separated maps (names or scene files), one environment each")
    split: str = _f("train", "which routes of the maps: train or test")
    max_episode_steps: int = _f(240, "episode length cap [decisions, 3 per second]")
    crowd: str = _f("", "crowd settings merged onto every route's own, NAME=VALUE,... (sim2d.crowd.CrowdConfig "
                        "fields) or stress (the stress set's p_inattentive, p_cut_in, p_nonyielding, "
                        "p_cross = 0.3); empty: each route's own crowd")
    n_critics: int = _f(5, "esac: critics in the ensemble (N); smbpo and sac have SAC's two")
    abort_threshold: float = _f(-200.0, "the Leave-No-Trace abort brakes when the ensemble minimum of Q of the "
                                        "proposed action is below this [reward units]")
    abort: bool = _f(True, "use the safety abort (off: SAC with N critics)")
    learning_starts: int = _f(1000, "environment steps of random actions before learning (and the abort)")
    buffer_size: int = _f(50000, "replay capacity [transitions]; a checkpoint holds its filled part "
                                 "(about 9 kB per transition)")
    batch: int = _f(256, "samples per update")
    lr: float = _f(3e-4, "Adam learning rate of the actor, the critics and the entropy coefficient")
    gamma: float = _f(0.99, "discount per decision")
    hidden: int = _f(256, "width of the two hidden layers of the actor and of each critic")
    updates_per_step: int = _f(1, "gradient updates per vector-environment step")
    horizon: int = _f(10, "smbpo: imagined rollout horizon H [decisions]")
    ensemble: int = _f(5, "smbpo: probabilistic dynamics models in the ensemble")
    real_ratio: float = _f(0.1, "smbpo: share of real transitions in each SAC batch (the rest imagined)")
    model_period: int = _f(250, "smbpo: environment steps between fits of the dynamics and collision models")
    model_updates: int = _f(200, "smbpo: gradient steps per model fit")
    model_hidden: int = _f(200, "smbpo: width of the models' two hidden layers")
    rollout_batch: int = _f(32, "smbpo: imagined rollouts started per vector-environment step")
    penalty_c: float = _f(0.0, "smbpo: the collision penalty C [reward units per step], the absorbing value "
                               "-C/(1-gamma); 0: the paper's bound (r_max - r_min)/gamma^H - r_max")
    unsafe_threshold: float = _f(0.5, "smbpo: the collision classifier's probability at or above which a state "
                                      "counts as unsafe")
    threads: int = _f(1, "torch threads", runtime=True)
    export: str | None = _f(None, "write the policy of --out's last checkpoint (the actor and, for the abort, "
                                  "the critics; no replay, no optimisers) to this file and exit", runtime=True)

    def __post_init__(self):
        super().__post_init__()
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {', '.join(ALGOS)}, not {self.algo!r}")
        if not self.map_list:
            raise ValueError("maps: give at least one map")
        for name in ("max_episode_steps", "n_critics", "buffer_size", "batch", "updates_per_step", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, not {getattr(self, name)!r}")
        if self.n_critics < 2:
            raise ValueError(f"n_critics must be at least 2 (an ensemble), not {self.n_critics}")
        if not (0 < self.gamma < 1 and self.lr > 0):
            raise ValueError("lr must be positive and gamma in (0, 1)")
        self.crowd_overrides  # a bad --crowd fails here, naming the item

    @property
    def crowd_overrides(self) -> dict:
        """``crowd`` as {name: value}, merged onto every route's crowd table (empty: the routes' own)."""
        from sim2d.crowd import parse_overrides

        return parse_overrides(self.crowd, "--crowd")

    @property
    def map_list(self) -> list[str]:
        return [m.strip() for m in self.maps.split(",") if m.strip()]

    def smbpo(self):
        """The :class:`leader.rl.smbpo.SMBPOConfig` of these options."""
        from leader.rl.smbpo import SMBPOConfig

        return SMBPOConfig(horizon=self.horizon, ensemble_size=self.ensemble, real_ratio=self.real_ratio,
                           model_period=self.model_period, model_updates=self.model_updates,
                           model_hidden=self.model_hidden, rollout_batch=self.rollout_batch,
                           penalty_c=self.penalty_c, unsafe_threshold=self.unsafe_threshold)


def resolve_config(given: dict) -> RLConfig:
    """The config of a run from the options typed (``--resume``: the run's own, runtime fields aside)."""
    # Runs saved before --crowd existed drove each route's own crowd.
    return leader_train.resolve_config(given, RLConfig, legacy=dict(crowd="", penalty_c=0.0, unsafe_threshold=0.5))


def make_vec_env(config: RLConfig):
    """One continuous-action :class:`DriveEnv` per map, in SB3's in-process vector environment."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from leader.rl.env import DriveEnv

    drive = DriveConfig(max_steps=config.max_episode_steps)
    crowd = config.crowd_overrides or None
    return DummyVecEnv([lambda m=m: DriveEnv(map=m, split=config.split, drive=drive, crowd=crowd)
                        for m in config.map_list])


def make_model(config: RLConfig, env):
    """The run's learner on ``env``, freshly initialised from ``config.seed``."""
    sac = dict(hidden=config.hidden, learning_rate=config.lr, buffer_size=config.buffer_size, batch_size=config.batch,
               gamma=config.gamma, learning_starts=config.learning_starts, gradient_steps=config.updates_per_step,
               seed=config.seed, verbose=0)
    if config.algo == "smbpo":
        from leader.rl.smbpo import make_smbpo

        return make_smbpo(env, smbpo=config.smbpo(), **sac)
    from leader.rl.esac import make_esac, make_sac

    if config.algo == "sac":
        return make_sac(env, **sac)

    return make_esac(env, n_critics=config.n_critics, abort_threshold=config.abort_threshold if config.abort else None,
                     **sac)


def policy_kwargs(config: RLConfig) -> dict:
    """The options of the run's policy (:class:`leader.rl.esac.ESACPolicy`) beyond its spaces."""
    if config.algo == "smbpo":
        from leader.rl import smbpo

        return smbpo.policy_kwargs(config.hidden)
    from leader.rl import esac

    if config.algo == "sac":
        return esac.policy_kwargs(2, None, config.hidden)

    return esac.policy_kwargs(config.n_critics, config.abort_threshold if config.abort else None, config.hidden)


def save_state(path: Path, model, counters: dict, config: RLConfig, previous: dict | None = None) -> Path:
    """Write the learner's whole state and the counters to ``path`` atomically, with the source commit
    (:func:`leader.learning.checkpoint.with_commit`; ``previous``: the metadata of the checkpoint a
    resumed run continues)."""
    policy, buffer = model.policy, model.replay_buffer
    filled = buffer.buffer_size if buffer.full else buffer.pos
    payload = {
        "format": FORMAT,
        "meta": json.dumps(with_commit(dict(counters=counters, config=asdict(config), replay_pos=int(buffer.pos),
                                            replay_full=bool(buffer.full), num_timesteps=int(model.num_timesteps),
                                            n_updates=int(model._n_updates), episode_num=int(model._episode_num),
                                            aborts=policy.num_aborts, decisions=policy.num_decisions), previous)),
        "policy": policy.state_dict(),
        "actor_optimizer": policy.actor.optimizer.state_dict(),
        "critic_optimizer": policy.critic.optimizer.state_dict(),
        "log_ent_coef": model.log_ent_coef.detach().clone(),
        "ent_coef_optimizer": model.ent_coef_optimizer.state_dict(),
        "replay": {k: torch.from_numpy(np.ascontiguousarray(getattr(buffer, k)[:filled])) for k in REPLAY_FIELDS},
    }
    if hasattr(model, "extra_state"):  # what a learner keeps beyond SAC's (SMBPO's models)
        payload["extra"] = model.extra_state()
    return atomic_save(path, payload)


def read_checkpoint(path: Path) -> dict:
    """:func:`save_state`'s payload from ``path`` (no code runs on loading).

    Raises:
        CheckpointError: no such file, unreadable, or not of this format.
    """
    payload = read_payload(path)
    if payload.get("format") != FORMAT:
        raise CheckpointError(path, f"not a {FORMAT} file")
    return payload


def read_policy(path: Path) -> tuple[dict, dict]:
    """The policy weights and the metadata of a run's checkpoint or of an exported policy.

    Returns:
        (state dict of the policy's networks in the file, metadata with the run's ``config``).

    Raises:
        CheckpointError: no such file, unreadable, of neither format, or without a policy or its config.
    """
    payload = read_payload(path)
    if payload.get("format") not in (FORMAT, POLICY_FORMAT):
        raise CheckpointError(path, f"not a {FORMAT} or {POLICY_FORMAT} file (leader train-rl writes them)")
    return _policy_parts(path, payload)


def _policy_parts(path: Path, payload: dict) -> tuple[dict, dict]:
    try:
        meta = json.loads(payload["meta"])
        state, config = payload["policy"], meta["config"]
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(path, f"holds no policy or no run config ({type(exc).__name__}: {exc})") from None
    if not isinstance(state, dict) or not isinstance(config, dict):
        raise CheckpointError(path, "its policy or its run config is not a table")
    return state, meta


def policy_networks(config: RLConfig) -> tuple[str, ...]:
    """The policy's networks that acting needs: the actor, and the critics where the abort reads them."""
    return ("actor", "critic") if policy_kwargs(config)["abort_threshold"] is not None else ("actor",)


def saved_config(path: Path, meta: dict) -> RLConfig:
    """The :class:`RLConfig` a checkpoint's metadata holds (as a finished run: not resuming, not exporting)."""
    unknown = sorted(set(meta["config"]) - {f.name for f in fields(RLConfig)})
    if unknown:
        raise CheckpointError(path, f"its run config has settings this version does not know: {', '.join(unknown)}")
    try:
        return RLConfig(**{**meta["config"], "resume": False, "export": None})
    except (TypeError, ValueError) as exc:
        raise CheckpointError(path, f"its run config is not valid ({exc})") from None


def export_policy(src: str | Path, dst: str | Path) -> Path:
    """Write the networks evaluation needs of a run's checkpoint, and its metadata, to ``dst`` atomically.

    The file (:data:`POLICY_FORMAT`) holds the actor, for a policy with the
    safety abort the critics it reads (not their targets), and the run's
    config and counters; no optimiser, no replay, no SMBPO models.

    Args:
        src: the run folder or its checkpoint file.
        dst: the file to write (not ``src`` itself).

    Raises:
        CheckpointError: ``src`` is not a readable full checkpoint, or ``dst`` is ``src``.
    """
    src = Path(src)
    if src.is_dir():
        src = src / CHECKPOINT
    dst = Path(dst)
    if dst.exists() and src.exists() and dst.resolve() == src.resolve():
        raise CheckpointError(dst, "is the checkpoint being exported: give another file")
    state, meta = _policy_parts(src, read_checkpoint(src))
    keep = tuple(f"{name}." for name in policy_networks(saved_config(src, meta)))
    small = {k: meta[k] for k in EXPORTED_META if k in meta}
    small["exported_from"] = str(src)
    return atomic_save(dst, {"format": POLICY_FORMAT, "meta": json.dumps(small),
                             "policy": {k: v.clone() for k, v in state.items() if k.startswith(keep)}})


def load_state(path: Path, model) -> dict:
    """Restore a learner built by :func:`make_model` from :func:`save_state`'s file; returns the metadata."""
    payload = read_checkpoint(path)
    meta = json.loads(payload["meta"])
    policy, buffer = model.policy, model.replay_buffer
    policy.load_state_dict(payload["policy"])
    policy.actor.optimizer.load_state_dict(payload["actor_optimizer"])
    policy.critic.optimizer.load_state_dict(payload["critic_optimizer"])
    with torch.no_grad():
        model.log_ent_coef.copy_(payload["log_ent_coef"])
    model.ent_coef_optimizer.load_state_dict(payload["ent_coef_optimizer"])
    for k in REPLAY_FIELDS:
        saved = payload["replay"][k].numpy()
        getattr(buffer, k)[: len(saved)] = saved
    buffer.pos, buffer.full = meta["replay_pos"], meta["replay_full"]
    model.num_timesteps, model._n_updates, model._episode_num = (meta["num_timesteps"], meta["n_updates"],
                                                                 meta["episode_num"])
    policy.num_aborts, policy.num_decisions = meta["aborts"], meta["decisions"]
    if hasattr(model, "load_extra_state"):
        if "extra" not in payload:
            raise CheckpointError(path, f"holds no {type(model).__name__} models (a checkpoint of another algorithm?)")
        model.load_extra_state(payload["extra"])
    return meta


class RLTrainer:
    """A run: the vector environment, the learner, the logs; :meth:`run` trains until the budget is spent."""

    def __init__(self, config: RLConfig, print_fn=print):
        self.config, self.print_fn = config, print_fn
        torch.set_num_threads(config.threads)
        self.out = Path(config.out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.env = make_vec_env(config)
        self.model = make_model(config, self.env)
        self.counters = dict(env_steps=0, episodes=0, updates=0, train_seconds=0.0)
        self.previous_meta = None  # the metadata of the checkpoint a resumed run continues
        if config.resume:
            self.previous_meta = load_state(self.out / CHECKPOINT, self.model)
            self.counters.update(self.previous_meta["counters"])
        else:
            (self.out / "config.json").write_text(json.dumps(asdict(config), indent=1))
        self.log_files = leader_train.TrainLog(self.out, self.counters["episodes"], self.counters["env_steps"],
                                               config.resume)
        self.fit_file = open(self.out / "model_fits.jsonl", "a" if config.resume else "w") \
            if config.algo == "smbpo" else None
        self.recent: deque = deque(maxlen=20)
        self._episodes: list[dict] = []

    # The callback's hooks (stable_baselines3 calls them from its rollout loop).

    def start(self) -> None:
        self.start_time = time.perf_counter()
        self.start_seconds = self.counters["train_seconds"]
        self.deadline = self.start_time + self.config.hours * 3600.0
        self.last_checkpoint = self.last_log = self.start_time
        self.last_checkpoint_steps = self.log_steps = self.model.num_timesteps
        self.log_updates = self.model._n_updates
        self.log_aborts = (self.model.policy.num_aborts, self.model.policy.num_decisions)
        self.log_value_sum = self.model.policy.value_sum
        self.interval_speed = [0.0, 0]  # sum of the speeds after each environment step of the interval, count
        self._episodes = [self._new_episode(info) for info in self.env.reset_infos]

    @staticmethod
    def _new_episode(reset_info: dict) -> dict:
        return dict(info=reset_info, positions=[reset_info["ego_xy"]], actions=[], rewards=[], speeds=[],
                    collisions=[])

    def on_step(self, rewards, dones, infos) -> bool:
        """Record the vector step; False stops training (budget spent)."""
        self._sync_counters()
        for i, (r, done, info) in enumerate(zip(rewards, dones, infos)):
            ep = self._episodes[i]
            ep["rewards"].append(float(r))
            self.interval_speed[0] += float(info["speed"])
            self.interval_speed[1] += 1
            for key, name in (("actions", "action"), ("speeds", "speed"), ("collisions", "collisions"),
                              ("positions", "ego_xy")):
                ep[key].append(info[name])
            if done:
                self._finish(i, ep)
                self._episodes[i] = self._new_episode(self.env.reset_infos[i])
        now = time.perf_counter()
        if now - self.last_log >= self.config.log_seconds:
            self.log(now)
        total = self.config.total_steps
        return now < self.deadline and not (total and self.model.num_timesteps >= total)

    def on_rollout_end(self) -> None:
        """Checkpoint when due (the step's transitions are in the replay by now)."""
        config, now = self.config, time.perf_counter()
        steps = self.model.num_timesteps
        if (now - self.last_checkpoint >= config.checkpoint_minutes * 60.0
                or (config.checkpoint_steps and steps - self.last_checkpoint_steps >= config.checkpoint_steps)):
            self.checkpoint()

    def _sync_counters(self) -> None:
        self.counters.update(env_steps=int(self.model.num_timesteps), updates=int(self.model._n_updates),
                             train_seconds=self.start_seconds + time.perf_counter() - self.start_time)

    def _finish(self, i: int, ep: dict) -> None:
        metrics = episode_metrics(actions=ep["actions"], rewards=ep["rewards"], speeds=ep["speeds"],
                                  positions=ep["positions"], collisions=ep["collisions"],
                                  latencies=[0.0] * len(ep["actions"])).to_dict()
        self.counters["episodes"] += 1
        c, info = self.counters, ep["info"]
        row = dict(episode=c["episodes"], env_steps=c["env_steps"], updates=c["updates"],
                   wall_s=round(c["train_seconds"], 1),
                   phase="warmup" if c["env_steps"] < self.config.learning_starts else "learned", actor=i,
                   actor_episode=None, map=info["map"], route=info["route"], seed=info["seed"], version=c["updates"],
                   **metrics)
        self.recent.append(row)
        self.log_files.episode(row)

    def log(self, now: float | None = None) -> None:
        """A log.jsonl row and TensorBoard scalars since the last one, and a progress line unless quiet."""
        now = time.perf_counter() if now is None else now
        self._sync_counters()
        c, policy = self.counters, self.model.policy
        dt = max(now - self.last_log, 1e-9)
        values = self.model.logger.name_to_value
        decisions = policy.num_decisions - self.log_aborts[1]
        recent = list(self.recent)

        def mean(key):
            return float(np.mean([r[key] for r in recent])) if recent else None

        judged = decisions if policy.abort_threshold is not None else 0
        speed_sum, speed_count = self.interval_speed
        row = dict(env_steps=c["env_steps"], episodes=c["episodes"], updates=c["updates"],
                   wall_s=round(c["train_seconds"], 1), buffer=self.model.replay_buffer.size(),
                   sps=(c["env_steps"] - self.log_steps) / dt, updates_per_second=(c["updates"] - self.log_updates) / dt,
                   critic_loss=values.get("train/critic_loss"), actor_loss=values.get("train/actor_loss"),
                   ent_coef=values.get("train/ent_coef"), recent_reward=mean("reward"),
                   recent_collision_rate=mean("collisions_per_1000_steps"), recent_mean_speed=mean("mean_speed"),
                   interval_mean_speed=speed_sum / speed_count if speed_count else None,
                   policy_decisions=decisions,
                   abort_share=(policy.num_aborts - self.log_aborts[0]) / judged if judged else None,
                   pessimistic_value=(policy.value_sum - self.log_value_sum) / judged if judged else None)
        for key in SMBPO_LOSSES:
            if values.get(f"train/{key}") is not None:
                row[key] = values[f"train/{key}"]
        self.log_files.interval(row)
        for fit in getattr(self.model, "fit_log", ()):  # SMBPO: one line per model fit
            self.fit_file.write(json.dumps(fit) + "\n")
        if getattr(self.model, "fit_log", None):
            self.fit_file.flush()
            self.model.fit_log.clear()
        for key, tag in (("actor_loss", "losses/actor_loss"), ("ent_coef", "losses/ent_coef"),
                         ("abort_share", "charts/abort_share"), ("pessimistic_value", "charts/pessimistic_value"),
                         ("interval_mean_speed", "charts/interval_mean_speed"),
                         *((key, f"losses/{key}") for key in SMBPO_LOSSES)):
            if row.get(key) is not None:
                self.log_files.writer.add_scalar(tag, row[key], c["env_steps"])
        if not self.config.quiet:
            def fmt(v):
                return "-" if v is None else format(v, ".3g")
            self.print_fn(f"[{row['wall_s'] / 60:6.1f} min] steps {row['env_steps']:>7} eps {row['episodes']:>5} "
                          f"upd {row['updates']:>7} Lc {fmt(row['critic_loss'])} La {fmt(row['actor_loss'])} "
                          f"R {fmt(row['recent_reward'])} col/1k {fmt(row['recent_collision_rate'])} "
                          f"v {fmt(row['recent_mean_speed'])} v_int {fmt(row['interval_mean_speed'])} "
                          f"abort {fmt(row['abort_share'])} Qmin {fmt(row['pessimistic_value'])} "
                          + (f"C {fmt(row.get('penalty_c'))}/{fmt(row.get('penalty_bound'))} "
                             f"fp {fmt(row.get('heldout_false_positive_rate'))} " if 'penalty_c' in row else "")
                          + f"sps {row['sps']:.1f}")
        self.last_log, self.log_steps, self.log_updates = now, c["env_steps"], c["updates"]
        self.log_aborts = (policy.num_aborts, policy.num_decisions)
        self.log_value_sum = policy.value_sum
        self.interval_speed = [0.0, 0]

    def checkpoint(self) -> Path:
        self._sync_counters()
        path = save_state(self.out / CHECKPOINT, self.model, self.counters, self.config, self.previous_meta)
        self.last_checkpoint, self.last_checkpoint_steps = time.perf_counter(), self.model.num_timesteps
        return path

    def run(self) -> dict:
        """Train until the wall-clock budget or ``total_steps``; checkpoint at the end; the final counters."""
        from stable_baselines3.common.callbacks import BaseCallback

        trainer = self

        class Hooks(BaseCallback):
            def _on_training_start(self) -> None:
                trainer.start()

            def _on_step(self) -> bool:
                return trainer.on_step(self.locals["rewards"], self.locals["dones"], self.locals["infos"])

            def _on_rollout_end(self) -> None:
                trainer.on_rollout_end()

        total = self.config.total_steps
        budget = total - self.model.num_timesteps if total else 10**12
        try:
            if budget > 0:
                self.model.learn(total_timesteps=budget, callback=Hooks(), reset_num_timesteps=False,
                                 log_interval=None, progress_bar=False)
            else:
                self.start()
            self.log()
            self.checkpoint()
        finally:
            self.log_files.close()
            if self.fit_file is not None:
                self.fit_file.close()
            self.env.close()
        return dict(self.counters)


def train(config: RLConfig, print_fn=print) -> dict:
    """Run (or resume) RL training, or with ``export`` write the run's policy; returns the final counters."""
    if config.export:
        path = export_policy(config.out, config.export)
        print_fn(f"exported {Path(config.out) / CHECKPOINT} -> {path} ({path.stat().st_size / 1e6:.2f} MB)")
        return {}
    return RLTrainer(config, print_fn).run()
