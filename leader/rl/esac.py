"""ESAC: soft actor-critic with an ensemble of critics and the Leave-No-Trace safety abort.

Built on Stable-Baselines3's SAC. Its ``n_critics`` already gives what ESAC
needs of the learner: N critics trained on one shared target, the ensemble
minimum of the target critics at the next state, and an actor that
maximises the ensemble minimum of ``Q(s, pi(s))`` (minus the entropy
term). Only the policy is subclassed (:class:`ESACPolicy`), for the abort.

The pessimistic value is the ensemble minimum, not the mean minus k standard
deviations. With the handful of critics a 2-core machine trains (5 by
default), the standard deviation of five numbers is itself a noisy estimate
and ``mean - k std`` adds a constant k to tune; the minimum of N critics is a
lower quantile of the ensemble whose pessimism grows with N, needs no
constant, and is the very quantity SAC's target and actor already use, so
the abort judges an action by the value the actor was trained on.

The Leave-No-Trace abort (Eysenbach et al., ICLR 2018, with the ensemble's
value as the safety critic, as in ESAC): at every decision, when the
pessimistic value of the action the actor proposes falls below
``abort_threshold``, the ego brakes instead (the action space's lower bound:
-3 m/s^2, the planners' DEC). The abort also acts while training, after the
warm-up of random actions, so the replay holds the braking that was done.
Values are in the reward's units: standing still for ever is worth
``-1 / (1 - gamma)`` (-100 at gamma = 0.99), a collision at the speed limit
``-COLLISION * (v_max^2 + COLLISION_BASE)`` (-730), so the default
threshold of -200 reads "the critics foresee a loss the size of a collision".

Plain SAC (``leader train-rl --algo sac``, :func:`make_sac`) is this learner
with SAC's two critics and no abort: the same code path, so that the two
differ in the abort and the ensemble's size only.
"""

from __future__ import annotations

import torch
from stable_baselines3 import SAC
from stable_baselines3.common.logger import Logger
from stable_baselines3.sac.policies import SACPolicy

DEFAULT_ABORT_THRESHOLD = -200.0
"""The pessimistic value [reward units] below which the abort brakes (see the module docstring)."""


class ESACPolicy(SACPolicy):
    """SAC's policy, acting on the actor's action unless the critics' pessimistic value of it is below a threshold.

    Args:
        abort_threshold: the threshold [reward units], or None for no abort (plain SAC with N critics).
        (the rest as :class:`stable_baselines3.sac.policies.SACPolicy`; ``n_critics`` is N.)
    """

    def __init__(self, *args, abort_threshold: float | None = DEFAULT_ABORT_THRESHOLD, **kwargs):
        super().__init__(*args, **kwargs)
        self.abort_threshold = None if abort_threshold is None else float(abort_threshold)
        self.num_decisions = 0
        """Actions the policy chose (after warm-up, while training, and when evaluated)."""
        self.num_aborts = 0
        """Of those, how many the abort replaced by braking."""
        self.value_sum = 0.0
        """Sum of the pessimistic values of the proposed actions the abort judged (for the logs' mean)."""

    def _get_constructor_parameters(self) -> dict:
        return {**super()._get_constructor_parameters(), "abort_threshold": self.abort_threshold}

    def pessimistic_value(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """(B,) the ensemble minimum of the critics' Q(obs, actions); ``actions`` scaled to [-1, 1], (B, A)."""
        return torch.cat(self.critic(obs, actions), dim=1).min(dim=1).values

    def brake(self, like: torch.Tensor) -> torch.Tensor:
        """The fallback action, scaled: the action space's lower bound (full braking) in every dimension."""
        return torch.full_like(like, -1.0)

    def _predict(self, observation, deterministic: bool = False) -> torch.Tensor:
        actions = self.actor(observation, deterministic)
        self.num_decisions += len(actions)
        if self.abort_threshold is None:
            return actions
        value = self.pessimistic_value(observation, actions)
        self.value_sum += float(value.sum())
        unsafe = value < self.abort_threshold
        self.num_aborts += int(unsafe.sum())
        return torch.where(unsafe[:, None], self.brake(actions), actions)


def make_esac(env, *, n_critics: int = 5, abort_threshold: float | None = DEFAULT_ABORT_THRESHOLD,
              hidden: int = 256, **sac_kwargs) -> SAC:
    """An ESAC learner on ``env`` (a Gymnasium env or an SB3 VecEnv with a continuous action Box).

    Args:
        n_critics: the ensemble's size N, >= 2.
        abort_threshold: the abort's threshold [reward units], None for none.
        hidden: width of the actor's and each critic's two hidden layers.
        sac_kwargs: passed to :class:`stable_baselines3.SAC` (``learning_rate``, ``buffer_size``,
            ``batch_size``, ``gamma``, ``learning_starts``, ``seed``, ...).
    """
    if n_critics < 2:
        raise ValueError(f"ESAC needs an ensemble: n_critics must be at least 2, not {n_critics}")
    model = SAC(ESACPolicy, env, policy_kwargs=policy_kwargs(n_critics, abort_threshold, hidden), device="cpu",
                **sac_kwargs)
    model.set_logger(silent_logger())
    return model


def make_sac(env, *, hidden: int = 256, **sac_kwargs) -> SAC:
    """Plain SAC on ``env``: :func:`make_esac` with SAC's two critics (the minimum of the twin) and no abort."""
    return make_esac(env, n_critics=2, abort_threshold=None, hidden=hidden, **sac_kwargs)


def silent_logger() -> Logger:
    """An SB3 logger that keeps the values recorded (``logger.name_to_value``) and writes nothing anywhere.

    Without a logger of its own, every ``learn()`` without a TensorBoard folder
    makes SB3 create a ``SB3-<date>`` folder in the system's temporary folder;
    a run writes its logs itself (:mod:`leader.rl.train`), so the learners get
    this one (:func:`make_esac`, :func:`leader.rl.smbpo.make_smbpo`).
    """
    return Logger(folder=None, output_formats=[])


def policy_kwargs(n_critics: int, abort_threshold: float | None, hidden: int) -> dict:
    """:class:`ESACPolicy`'s options beyond the spaces: N critics, the abort's threshold, two hidden layers."""
    return dict(n_critics=int(n_critics), abort_threshold=abort_threshold, net_arch=[int(hidden), int(hidden)])
