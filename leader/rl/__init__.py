"""Reinforcement learning over the driving task: a Gymnasium environment and the RL baselines.

Importing this package registers ``sim2d/Drive-v0`` with Gymnasium; without
an import first, ``gymnasium.make("leader.rl:sim2d/Drive-v0", ...)`` does the
same (Gymnasium imports the module named before the colon).

Needs the ``rl`` extra (gymnasium, stable-baselines3).
"""

from __future__ import annotations

from leader.rl import env as _env

_env.register()
