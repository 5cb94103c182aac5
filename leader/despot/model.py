"""The model interface the search is compiled against.

A model is a POMDP written as three numba functions (and two optional ones)
over one state row (a 1-D float64 array) and its *data*: a tuple (plain or a module-level
``NamedTuple``, which numba reads by attribute) of arrays, scalars, or such
tuples. The model reads its data and never writes it, except for buffers it
keeps apart and names as scratch (the driving model's ``Data.scratch``),
whose contents mean nothing between calls:

``step(state, action, rand, data) -> (reward, obs, terminal)``
    Advances ``state`` in place by one step of ``action`` (int64), using the
    uniform number ``rand`` in [0, 1) as the only source of chance, and returns
    the reward (float64), the observation as an int64 key (equal keys mean
    equal observations; the tree branches on it), and whether the state is
    terminal (bool). Same inputs, same outputs: the scenario's random number
    makes the step deterministic.

``default_action(state, depth, rand, data) -> action``
    The default (rollout) policy, an int64 in [0, num_actions). ``depth`` is
    the step's index from the root, ``rand`` a uniform number of the scenario
    at that depth drawn apart from the step's. The rollout value is a lower
    bound only if the policy uses what the agent knows: keep the agent's
    information (its belief, or the parts of the state it observes) in the row
    and decide on that, never on hidden parts of the row.

``upper_bound(state, depth, discount, data) -> value``
    An upper bound (float64) on the discounted value from ``state`` onwards,
    not discounted to the root (the search does that).

``rollout(state, depth, rand, prand, data, discount, rollout_depth) -> (value, steps)``
    Optional: the default policy's discounted return from ``state`` at
    ``depth`` over at most ``rollout_depth`` steps, and the steps it took,
    where ``rand`` and ``prand`` are the scenario's rows of the random tables
    (column ``depth + t`` drives step t) and ``state`` may be overwritten. It
    must return what the search's own loop would (``default_action``, then
    ``step``, until terminal, summing discounted rewards in that order), only
    faster: a closed form, or work shared between calls in scratch buffers;
    unless its data asks for a documented approximation (the driving model's
    ``Params.light_rollouts``).

``rollout_group(rows, members, m, ks, weights, depth, rand, prand, data, discount, rollout_depth, values) -> steps``
    Optional: the default policy's returns for the ``m`` scenarios of one new
    node at once: ``values[j]`` (float64, at least m long) is the return from
    ``rows[members[j]]`` as scenario ``ks[j]`` (``rand``, ``prand`` the whole
    random tables, ``weights`` the scenarios' weights by ``k``), and the steps
    they took in all are returned. The rows may be overwritten. Unless the
    model's ``set_policy`` says otherwise, these are the same bits as one
    ``rollout`` each: the node's scenarios share their history, so a model
    whose policy reads only the agent's information decides once per step for
    all of them.

A model's default policy may instead act on a node's scenarios as a set
(``Model.set_policy``), as the C++ DESPOT's particle policies do (its
MODE-MDP: the best action at the particles' most likely state). Then
``rollout_group`` defines the policy: the search rolls out every node's
scenarios together, the root's included, and ``default_action`` is the
policy on a set of one scenario (the profile's yardstick; the search's
answer where the root never got room to expand). Such a model has no
``rollout`` and no ``rollout_reuse``.

All of them must be module-level ``@numba.njit(cache=True)`` functions: the
search is compiled once per model by generating a module that imports them by
name (see :mod:`leader.despot.search`). ``data`` is passed to every call; a
search may take other data (the next planning step's lanes, say:
``planner.search(states, weights, rng, data)``) as long as its structure, its
scalars' types and its arrays' dtypes, dimensions and writeability stay the
same, or numba compiles again.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np


@dataclasses.dataclass(frozen=True)
class Model:
    """A POMDP for the search: its numba functions, sizes and data."""

    name: str
    """Short name, used in messages and generated module names."""

    num_actions: int
    """Actions are 0 .. num_actions - 1."""

    state_dim: int
    """Length of a state row [floats]."""

    step: Any
    """numba dispatcher: ``step(state, action, rand, data) -> (reward, obs, terminal)``."""

    default_action: Any
    """numba dispatcher: ``default_action(state, depth, rand, data) -> action``."""

    upper_bound: Any
    """numba dispatcher: ``upper_bound(state, depth, discount, data) -> value``."""

    data: tuple = ()
    """The data handed to every model call: a tuple of arrays, scalars or such tuples."""

    discount: float | None = None
    """The discount the model's bounds were computed for, or None where they
    take it from the planner; a planner with another discount refuses the model."""

    rollout: Any = None
    """Optional numba dispatcher: ``rollout(state, depth, rand, prand, data,
    discount, rollout_depth) -> (value, steps)``, the default policy's return
    computed faster than step by step; None: the search steps the policy."""

    rollout_group: Any = None
    """Optional numba dispatcher: ``rollout_group(rows, members, m, ks, weights, depth, rand,
    prand, data, discount, rollout_depth, values) -> steps``, the rollouts of one
    new node's scenarios together (the module says what it must return); None:
    one ``rollout`` (or the search's own loop) per scenario."""

    set_policy: bool = False
    """Whether the default policy acts on a node's scenarios as a set (``rollout_group``
    defines it; the module says what that asks of the model)."""

    rollout_reuse: Any = None
    """Optional Python function ``rollout_reuse(data) -> bool``: whether, on this data,
    ``rollout`` and ``rollout_group`` return what the search's own loop
    (``default_action``, then ``step``) would, bit for bit, so that the search may
    carry a parent's rollout on to a child instead of rolling out afresh
    (``PlannerConfig.rollout_memory_mb``; :mod:`leader.despot._kernels` says how).
    None: never (every rollout is the model's own, afresh)."""

    def __post_init__(self) -> None:
        if self.num_actions < 1:
            raise ValueError(f"model {self.name!r}: num_actions must be at least 1")
        if self.state_dim < 1:
            raise ValueError(f"model {self.name!r}: state_dim must be at least 1")
        for field in ("step", "default_action", "upper_bound", "rollout", "rollout_group"):
            fn = getattr(self, field)
            if fn is None and field in ("rollout", "rollout_group"):
                continue
            if not hasattr(fn, "py_func"):
                raise TypeError(f"model {self.name!r}: {field} must be a numba @njit function")
            if "<locals>" in fn.py_func.__qualname__:
                raise TypeError(
                    f"model {self.name!r}: {field} must be defined at module level, "
                    f"not inside a function ({fn.py_func.__qualname__})"
                )
        if self.set_policy and (self.rollout_group is None or self.rollout is not None
                                or self.rollout_reuse is not None):
            raise ValueError(
                f"model {self.name!r}: a set policy is defined by rollout_group alone "
                "(it needs one, and takes no rollout or rollout_reuse)"
            )
        if not _is_data(self.data):
            raise TypeError(
                f"model {self.name!r}: data must be a tuple of numpy arrays, numbers or such tuples"
            )


def _is_data(value: Any) -> bool:
    """Whether ``value`` is a tuple of arrays, numbers or (recursively) such tuples."""
    if not isinstance(value, tuple):
        return False
    return all(
        isinstance(v, (np.ndarray, bool, int, float, np.number, np.bool_)) or _is_data(v)
        for v in value
    )
