"""The RL baselines as drivers: a ``leader train-rl`` checkpoint's policy, and one episode of it on DriveEnv.

The planner registry (:data:`leader.attention.PLANNERS`) names ``esac`` and
``smbpo`` with :func:`load_esac` and :func:`load_smbpo` as their entry points;
the evaluation protocol drives them with :class:`PolicyEpisode` on the world
that the planners' episode of the same scene, route, crowd and seed drives
(:class:`leader.driving.loop.WorldLoop`, through :class:`leader.rl.env.DriveEnv`),
and scores them with the same :func:`leader.metrics.episode_metrics`.

The policy acts deterministically (the mean action of SAC's squashed Gaussian);
ESAC's safety abort acts as in training, since it is part of the method.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import torch

from leader.driving.loop import DriveConfig
from leader.learning.checkpoint import CheckpointError
from leader.metrics import EpisodeMetrics, episode_metrics
from leader.rl import env as env_mod
from leader.rl import train as train_mod


SHIPPED_DIR = Path(__file__).resolve().parent / "data"
"""The shipped policies, one ``ALGO.pt`` per algorithm (``data/README.md`` says how each was made)."""


def shipped_policy(algo: str) -> Path | None:
    """The policy file shipped for ``algo`` (``esac``, ``smbpo``), or None where none ships."""
    path = SHIPPED_DIR / f"{algo}.pt"
    return path if path.is_file() else None


class RLPolicy:
    """A trained RL baseline's policy: observation -> acceleration [m/s^2].

    Attributes:
        algo: ``esac`` or ``smbpo``.
        path: the checkpoint file.
        policy: the SB3 policy (:class:`leader.rl.esac.ESACPolicy`), in evaluation mode.
        drive: the episode settings the policy was trained under (its observation's shape).
    """

    name = "rl"

    def __init__(self, algo: str, path: Path, policy, drive: DriveConfig):
        self.algo, self.path, self.policy, self.drive = algo, path, policy, drive
        self.name = algo

    def act(self, obs: np.ndarray) -> np.ndarray:
        """(1,) the acceleration [m/s^2] for one observation (:class:`leader.rl.env.DriveEnv`'s)."""
        with torch.no_grad():
            action, _ = self.policy.predict(obs, deterministic=True)
        return action


SHIPPED = "shipped"
"""The checkpoint name of an algorithm's shipped policy (what an evaluation log records for it, so that
the log reads the same on every machine and clone)."""


def checkpoint_file(checkpoint: str | os.PathLike, algo: str | None = None) -> Path:
    """The checkpoint file of a path that is one, of a run folder (its ``last.pt``), or, for
    :data:`SHIPPED`, ``algo``'s shipped policy.

    Raises:
        leader.learning.checkpoint.CheckpointError: :data:`SHIPPED` where no policy ships for ``algo``.
    """
    if str(checkpoint) == SHIPPED:
        path = shipped_policy(algo) if algo else None
        if path is None:
            raise CheckpointError(Path(f"<{algo}>"), f"no {algo} policy ships in {SHIPPED_DIR}: give a checkpoint")
        return path
    path = Path(checkpoint)
    return path / train_mod.CHECKPOINT if path.is_dir() else path


def load_policy(algo: str, checkpoint: str | os.PathLike | None) -> RLPolicy:
    """The policy of a ``leader train-rl --algo ALGO`` run: its checkpoint, its folder, or its exported policy.

    An exported file (``leader train-rl --out RUN --export FILE``) loads as the
    run's checkpoint does and acts alike: it holds the networks acting reads
    (:func:`leader.rl.train.policy_networks`); the critics' targets, which it
    leaves out, keep their initial values and are never read.

    Raises:
        leader.learning.checkpoint.CheckpointError: no checkpoint given, unreadable, one of another algorithm,
            or one whose networks do not fit its own settings.
    """
    from leader.rl.esac import ESACPolicy

    if checkpoint is None:
        raise CheckpointError(Path(f"<{algo}>"), f"the {algo} planner drives a trained policy: give its "
                                                 f"checkpoint (leader eval --rl-checkpoint {algo}=RUN/last.pt "
                                                 f"or an exported FILE)")
    path = checkpoint_file(checkpoint, algo)
    state, meta = train_mod.read_policy(path)
    config = train_mod.saved_config(path, meta)
    if config.algo != algo:
        raise CheckpointError(path, f"was trained with --algo {config.algo}, not {algo}")
    drive = DriveConfig(max_steps=config.max_episode_steps)
    spaces = env_mod.spaces(drive, env_mod.ObsConfig(), "continuous")
    policy = ESACPolicy(*spaces, lr_schedule=lambda _: 0.0, **train_mod.policy_kwargs(config))
    try:
        missing, unexpected = policy.load_state_dict(state, strict=False)
    except RuntimeError as exc:  # a tensor of another shape
        raise CheckpointError(path, f"its networks do not fit its run's settings ({exc})") from None
    needed = tuple(f"{name}." for name in train_mod.policy_networks(config))
    missing = [k for k in missing if k.startswith(needed)]
    if missing or unexpected:
        raise CheckpointError(path, f"its policy does not fit its run's settings: missing {missing[:3]}, "
                                    f"unexpected {list(unexpected)[:3]}")
    policy.set_training_mode(False)
    return RLPolicy(algo, path, policy, drive)


def load_esac(seed: int = 0, checkpoint=None) -> RLPolicy:
    """The ``esac`` planner's policy (``seed`` unused: the policy acts deterministically)."""
    return load_policy("esac", checkpoint)


def load_sac(seed: int = 0, checkpoint=None) -> RLPolicy:
    """The policy of a ``leader train-rl --algo sac`` run (plain SAC, the ablation; ``seed`` unused)."""
    return load_policy("sac", checkpoint)


def load_smbpo(seed: int = 0, checkpoint=None) -> RLPolicy:
    """The ``smbpo`` planner's policy (``seed`` unused: the policy acts deterministically)."""
    return load_policy("smbpo", checkpoint)


class PolicyEpisode:
    """One episode of an RL policy on a scene's route: :class:`leader.driving.loop.Episode`'s world and metrics.

    Args:
        scene: the scene (:class:`sim2d.scene.Scene`).
        route: one of its routes.
        policy: :class:`RLPolicy`.
        drive: the episode's settings (``max_steps``; the observation's slots must be the policy's).
        seed: the episode's seed (``Episode``'s).
        crowd: the crowd settings, or None for the route's own (``Episode``'s).
    """

    def __init__(self, scene, route, policy: RLPolicy, drive: DriveConfig, seed: int, crowd: dict | None = None):
        self.env = env_mod.DriveEnv(map=scene, route=route.name, split=route.split, drive=drive, crowd=crowd)
        self.policy, self.seed = policy, int(seed)

    def run(self) -> EpisodeMetrics:
        """Drive until the episode ends; its metrics (the latency is the policy's decision time)."""
        obs, info = self.env.reset(seed=self.seed)
        record = dict(actions=[], rewards=[], speeds=[], positions=[info["ego_xy"]], collisions=[], latencies=[],
                      at_fault_collisions=[])
        done = False
        while not done:
            t0 = time.perf_counter()
            action = self.policy.act(obs)
            record["latencies"].append(time.perf_counter() - t0)
            obs, reward, terminated, truncated, info = self.env.step(action)
            for key, value in (("actions", info["action"]), ("rewards", reward), ("speeds", info["speed"]),
                               ("positions", info["ego_xy"]), ("collisions", info["collisions"]),
                               ("at_fault_collisions", info["at_fault_collisions"])):
                record[key].append(value)
            done = terminated or truncated
        return episode_metrics(**record)
