"""The driving POMDP's actions and reward (paper, appendix C): one definition for the world and the model.

Actions: ACC, CUR, DEC change the ego's speed by ``+ACCEL``, 0 and
``-ACCEL`` [m/s^2] for one step. Reward of a step, with ``v`` the ego's
speed after it [m/s] and ``v_max`` its speed limit [m/s]:

- ``(v - v_max) / v_max`` every step (at most 0: the speed term);
- ``-ACTION_COST`` for ACC or DEC (smooth driving);
- ``-COLLISION * (v^2 + COLLISION_BASE)`` on a collision.

An environment that lets the ego choose any acceleration ``a`` in
``[-ACCEL, ACCEL]`` pays the action cost in proportion, ``ACTION_COST *
|a| / ACCEL`` (:func:`accel_reward`), so ``a = +-ACCEL`` and ``a = 0`` pay
exactly what ACC / DEC and CUR pay.

The functions are plain Python that numba compiles into its callers
(``numba.extending.register_jitable``): the closed loop (and any Python
environment) calls them as they are, the planner's model
(:mod:`leader.driving.model`) from nopython code, so both compute the same
floats in the same order and no kernel of their own is compiled or cached.
The planner's model adds one charge of its own on a collision (its terminal
value); that is its only difference to this reward.
"""

from __future__ import annotations

from numba.extending import register_jitable

ACC, CUR, DEC = 0, 1, 2
NUM_ACTIONS = 3
ACTION_NAMES = ("ACC", "CUR", "DEC")
"""Names of the actions, by index."""

ACCEL = 3.0
"""Size of the acceleration of ACC and of the deceleration of DEC [m/s^2]."""
ACTION_COST = 0.1
"""The charge for ACC or DEC [reward units]."""
COLLISION = 20.0
COLLISION_BASE = 0.5
"""A collision at speed v [m/s] costs ``COLLISION * (v^2 + COLLISION_BASE)``."""


@register_jitable
def acceleration(action):
    """The ego's acceleration [m/s^2] under ``action`` (ACC, CUR or DEC; anything else: 0)."""
    if action == ACC:
        return ACCEL
    if action == DEC:
        return -ACCEL
    return 0.0


@register_jitable
def driving_reward(speed, v_max, action):
    """The reward of a step without collision: the speed term and the action's cost.

    Args:
        speed: the ego's speed after the step [m/s].
        v_max: its speed limit [m/s], > 0.
        action: ACC, CUR or DEC.
    """
    r = (speed - v_max) / v_max
    if action != CUR:
        r -= ACTION_COST
    return r


@register_jitable
def collision_penalty(speed):
    """The charge for a collision at ego speed ``speed`` [m/s] (a float, or an array of speeds)."""
    return COLLISION * (speed * speed + COLLISION_BASE)


@register_jitable
def reward(speed, v_max, action, collided):
    """The paper's reward of one step (what the world pays and the metrics sum).

    Args:
        speed: the ego's speed after the step [m/s].
        v_max: its speed limit [m/s], > 0.
        action: ACC, CUR or DEC.
        collided: the ego hit an agent during the step.
    """
    r = driving_reward(speed, v_max, action)
    if collided:
        r -= collision_penalty(speed)
    return r


@register_jitable
def accel_reward(speed, v_max, accel, collided):
    """The reward of one step under a continuous acceleration (``accel_reward(v, v_max, +-ACCEL, c)`` and
    ``accel_reward(v, v_max, 0, c)`` equal :func:`reward` under ACC / DEC and CUR).

    Args:
        speed: the ego's speed after the step [m/s].
        v_max: its speed limit [m/s], > 0.
        accel: the ego's acceleration during the step [m/s^2], in [-ACCEL, ACCEL].
        collided: the ego hit an agent during the step.
    """
    r = driving_reward(speed, v_max, CUR) - ACTION_COST * (abs(accel) / ACCEL)
    if collided:
        r -= collision_penalty(speed)
    return r
