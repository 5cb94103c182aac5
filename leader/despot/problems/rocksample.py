"""RockSample(n, k) (Smith and Simmons 2004): sample the good rocks, then leave east.

A rover on an n x n grid knows where k rocks lie but not which are good (each
is, independently, with probability 1/2). It moves North, East, South or
West, samples the rock under it (+10 if good, which makes it bad; -10 if
bad), or checks rock i from afar: the sensor reports the rock's true quality
with efficiency (1 + 2**(-d / 20)) / 2 at Euclidean distance d. Moving east
off the grid pays +10 and ends the problem. Moving into another edge, or
sampling where no rock lies, costs 100 and changes nothing (as in the DESPOT
code). Discount 0.95.

State row: ``[x, y, rock_0 .. rock_{k-1}]`` with 1.0 for good, 0.0 for bad.
Observations: 0 none, 1 good, 2 bad. Actions: 0 N, 1 E, 2 S, 3 W, 4 sample,
5 + i check rock i.

Default policy: move east (the DESPOT code's default lower bound; its
return in closed form, :func:`rollout`). Upper
bound: the value with every rock's quality known (the DESPOT code's MDP
bound), computed exactly over subsets of good rocks: from a rock just
sampled, go to the next good rock or leave, whichever is worth more.

Layouts: (7, 8) and (11, 11) are Smith and Simmons', and (4, 4), (5, 5) and
(5, 7) the C++ DESPOT's own (examples/cpp_models/rock_sample,
``BaseRockSample::Init_*``): the same cells in the same order as that code,
rover starting at (0, n // 2). No fixed (15, 15) layout is standard: the C++
draws k distinct cells (the start not excluded) from its random number
generator seeded by ``-r``, so its layout follows the seed; ours, like every
other (n, k), takes k distinct cells other than the start from numpy's
generator seeded with ``1000 * n + k``. ``make_problem(..., rocks=...)`` plays
any given layout (``bench/despot.py`` gives ours the C++'s drawn one).
"""

from __future__ import annotations

import dataclasses

import numba as nb
import numpy as np

from leader.despot import importance
from leader.despot.episode import Problem
from leader.despot.model import Model

NORTH, EAST, SOUTH, WEST, SAMPLE = range(5)
CHECK = 5  # CHECK + i checks rock i
OBS_NONE, OBS_GOOD, OBS_BAD = 0, 1, 2
REWARD_GOOD = 10.0
REWARD_BAD = -10.0
REWARD_EXIT = 10.0
REWARD_INVALID = -100.0
HALF_EFFICIENCY_DISTANCE = 20.0
DISCOUNT = 0.95
_DX = (0, 1, 0, -1)
_DY = (1, 0, -1, 0)

# Fixed layouts, (x, y) per rock, as the C++ DESPOT has them (its Init_N_K).
LAYOUTS = {
    (4, 4): ((3, 1), (2, 1), (1, 3), (1, 0)),
    (5, 5): ((2, 4), (0, 4), (3, 3), (2, 2), (4, 1)),
    (5, 7): ((1, 0), (2, 1), (1, 2), (2, 2), (4, 2), (0, 3), (3, 4)),
    (7, 8): ((2, 0), (0, 1), (3, 1), (6, 3), (2, 4), (3, 4), (5, 5), (1, 6)),
    (11, 11): ((0, 3), (0, 7), (1, 8), (2, 4), (3, 3), (3, 8), (4, 3), (5, 8), (6, 1),
               (9, 3), (9, 9)),
}
MAX_ROCKS = 20  # the upper bound's table has num_rocks * 2**num_rocks entries

# The model's data, by index.
D_GRID = 0  # (size, size) rock index at (x, y), or -1
D_ROCKS = 1  # (num_rocks, 2) rock cells (x, y)
D_EFFICIENCY = 2  # (size, size, num_rocks) a check's chance of reading right
D_KNOWN = 3  # (num_rocks, 2**num_rocks) values with known rocks, see _known_rocks_values
D_POWERS = 4  # (2 size + 2,) discount**t
D_SIZES = 5  # [size, num_rocks]


def layout(size: int, num_rocks: int) -> np.ndarray:
    """(num_rocks, 2) int64 rock cells (x, y) of RockSample(size, num_rocks): the
    fixed one in :data:`LAYOUTS`, else one drawn from a generator seeded by the
    size and the count."""
    if (size, num_rocks) in LAYOUTS:
        return np.array(LAYOUTS[(size, num_rocks)], dtype=np.int64)
    start = (0, size // 2)
    cells = [(x, y) for y in range(size) for x in range(size) if (x, y) != start]
    if num_rocks > len(cells):
        raise ValueError(f"RockSample({size}, {num_rocks}): more rocks than free cells")
    pick = np.random.default_rng(1000 * size + num_rocks).permutation(len(cells))[:num_rocks]
    return np.array([cells[i] for i in pick], dtype=np.int64)


@nb.njit(cache=True)
def _known_rocks_values(rock_xy, size, discount):
    """W[i, G]: value with the rover on rock i just after sampling it, G the set
    (bit mask, i not in it) of good rocks left: go on to the best next good rock
    j (d moves, +10 on sampling, then W[j, G - j]) or leave east."""
    k = rock_xy.shape[0]
    values = np.zeros((k, 1 << k))
    for mask in range(1 << k):  # subsets of G come before G in this order
        for i in range(k):
            if mask & (1 << i):
                continue
            best = REWARD_EXIT * discount ** (size - rock_xy[i, 0] - 1)
            for j in range(k):
                if mask & (1 << j):
                    d = abs(rock_xy[i, 0] - rock_xy[j, 0]) + abs(rock_xy[i, 1] - rock_xy[j, 1])
                    v = discount**d * (REWARD_GOOD + discount * values[j, mask ^ (1 << j)])
                    best = max(best, v)
            values[i, mask] = best
    return values


def _tables(size: int, rock_xy: np.ndarray, discount: float) -> tuple[np.ndarray, ...]:
    k = len(rock_xy)
    grid = np.full((size, size), -1, np.int64)  # grid[x, y] = rock index or -1
    for i, (x, y) in enumerate(rock_xy):
        grid[x, y] = i
    xs, ys = np.meshgrid(np.arange(size), np.arange(size), indexing="ij")
    # efficiency[x, y, i]: probability that checking rock i from (x, y) reads it right
    dist = np.hypot(xs[..., None] - rock_xy[:, 0], ys[..., None] - rock_xy[:, 1])
    efficiency = 0.5 * (1.0 + 2.0 ** (-dist / HALF_EFFICIENCY_DISTANCE))
    known = _known_rocks_values(rock_xy, size, discount)
    powers = discount ** np.arange(2 * size + 2, dtype=np.float64)
    # In the order of the D_* indices.
    return grid, rock_xy, efficiency, known, powers, np.array([size, k], np.int64)


@nb.njit(cache=True, inline="always")
def step(state, action, rand, data):
    grid = data[D_GRID]
    size = grid.shape[0]
    x = int(state[0])
    y = int(state[1])
    if action < SAMPLE:
        nx = x + (1 if action == EAST else -1 if action == WEST else 0)
        ny = y + (1 if action == NORTH else -1 if action == SOUTH else 0)
        if 0 <= nx < size and 0 <= ny < size:
            state[0] = nx
            state[1] = ny
            return 0.0, np.int64(OBS_NONE), False
        if nx == size:
            return REWARD_EXIT, np.int64(OBS_NONE), True
        return REWARD_INVALID, np.int64(OBS_NONE), False
    if action == SAMPLE:
        rock = grid[x, y]
        if rock < 0:
            return REWARD_INVALID, np.int64(OBS_NONE), False
        good = state[2 + rock] > 0.5
        state[2 + rock] = 0.0
        return (REWARD_GOOD if good else REWARD_BAD), np.int64(OBS_NONE), False
    rock = action - CHECK
    good = state[2 + rock] > 0.5
    right = rand < data[D_EFFICIENCY][x, y, rock]
    return 0.0, np.int64(OBS_GOOD if good == right else OBS_BAD), False


@nb.njit(cache=True, inline="always")
def default_action(state, depth, rand, data):
    return EAST


@nb.njit(cache=True, inline="always")
def rollout(state, depth, rand, prand, data, discount, rollout_depth):
    """The east-moving default policy's return in closed form (as the DESPOT
    code's east lower bound): nothing until the rover leaves, then +10, the
    discount taken by the same repeated products as the search's own loop."""
    steps = data[D_GRID].shape[0] - int(state[0])  # the last one leaves the grid
    if steps > rollout_depth:
        return 0.0, rollout_depth
    scale = 1.0
    for _ in range(steps - 1):
        scale *= discount
    return 0.0 + scale * REWARD_EXIT, steps


@nb.njit(cache=True, inline="always")
def upper_bound(state, depth, discount, data):
    rock_xy = data[D_ROCKS]
    known = data[D_KNOWN]
    powers = data[D_POWERS]
    size = data[D_GRID].shape[0]
    x = int(state[0])
    y = int(state[1])
    k = rock_xy.shape[0]
    mask = 0
    for i in range(k):
        if state[2 + i] > 0.5:
            mask |= 1 << i
    best = REWARD_EXIT * powers[size - x - 1]
    for j in range(k):
        if mask & (1 << j):
            d = abs(x - rock_xy[j, 0]) + abs(y - rock_xy[j, 1])
            best = max(best, powers[d] * (REWARD_GOOD + powers[1] * known[j, mask ^ (1 << j)]))
    return best


def check_rocks(size: int, num_rocks: int, rocks) -> np.ndarray:
    """``rocks`` as a (num_rocks, 2) int64 array of distinct cells (x, y) on the grid."""
    cells = np.asarray(rocks, dtype=np.int64)
    if cells.shape != (num_rocks, 2):
        raise ValueError(f"rocks must be ({num_rocks}, 2) cells (x, y), got shape {cells.shape}")
    if cells.min() < 0 or cells.max() >= size:
        raise ValueError(f"rocks must lie on the {size} x {size} grid, got {cells.tolist()}")
    if len({tuple(c) for c in cells.tolist()}) != num_rocks:
        raise ValueError(f"rocks must lie in distinct cells, got {cells.tolist()}")
    return cells


def make_model(size: int = 7, num_rocks: int = 8, rocks=None) -> Model:
    """RockSample(size, num_rocks) on the layout :func:`layout` gives, or on
    ``rocks`` ((num_rocks, 2) cells (x, y), rock i at row i) where given."""
    if size < 2:
        raise ValueError(f"size must be at least 2, got {size}")
    if not 1 <= num_rocks <= MAX_ROCKS:
        raise ValueError(f"num_rocks must lie in [1, {MAX_ROCKS}], got {num_rocks}")
    rock_xy = layout(size, num_rocks) if rocks is None else check_rocks(size, num_rocks, rocks)
    return Model(
        name=f"rocksample_{size}_{num_rocks}",
        num_actions=CHECK + num_rocks,
        state_dim=2 + num_rocks,
        step=step,
        default_action=default_action,
        upper_bound=upper_bound,
        rollout=rollout,
        data=_tables(size, rock_xy, DISCOUNT),
        discount=DISCOUNT,
    )


@dataclasses.dataclass(frozen=True)
class RockBelief:
    """Exact belief: the rover's cell and each rock's probability of being good.

    The rocks stay independent under every action (a check informs one rock,
    a sample settles one), so the product of marginals is exact.
    """

    x: int
    y: int
    good: np.ndarray
    """(num_rocks,) probabilities."""
    data: tuple[np.ndarray, ...]

    def distribution(self) -> np.ndarray:
        """(num_rocks, 2) p over each rock's quality (bad, good)."""
        return np.stack([1.0 - self.good, self.good], axis=1)

    def sample(self, num, rng, proposal=None):
        """State rows with rocks drawn from ``proposal`` ((num_rocks, 2), or None)."""
        values, weights = importance.sample_independent(self.distribution(), num, rng, proposal)
        rows = np.empty((num, 2 + len(self.good)))
        rows[:, 0] = self.x
        rows[:, 1] = self.y
        rows[:, 2:] = values
        return rows, weights

    def update(self, action, obs):
        size = self.data[D_GRID].shape[0]
        if action < SAMPLE:
            nx, ny = self.x + _DX[action], self.y + _DY[action]
            if 0 <= nx < size and 0 <= ny < size:
                return dataclasses.replace(self, x=nx, y=ny)
            return self
        good = self.good.copy()
        if action == SAMPLE:
            rock = self.data[D_GRID][self.x, self.y]
            if rock >= 0:
                good[rock] = 0.0
            return dataclasses.replace(self, good=good)
        rock = action - CHECK
        eff = self.data[D_EFFICIENCY][self.x, self.y, rock]
        like_good = eff if obs == OBS_GOOD else 1.0 - eff
        num = like_good * good[rock]
        good[rock] = num / (num + (1.0 - like_good) * (1.0 - good[rock]))
        return dataclasses.replace(self, good=good)


def make_problem(size: int = 7, num_rocks: int = 8, max_steps: int = 90, rocks=None) -> Problem:
    """Episodes of RockSample(size, num_rocks): every rock good with probability
    1/2, the rover at (0, size // 2), the belief uniform; ``rocks`` as in
    :func:`make_model`."""
    model = make_model(size, num_rocks, rocks)

    def initial(rng: np.random.Generator):
        belief = RockBelief(0, size // 2, np.full(num_rocks, 0.5), model.data)
        state = np.concatenate(([0.0, size // 2], rng.integers(2, size=num_rocks)))
        return state.astype(np.float64), belief

    return Problem(name=f"rocksample-{size}-{num_rocks}", model=model, discount=DISCOUNT,
                   max_steps=max_steps, initial=initial)
