"""Tag (Pineau, Gordon and Thrun 2003): catch an opponent that runs away.

The floor has 29 cells: a 10 x 2 corridor (x 0..9, y 0..1) with a 3 x 3 room
on top of it (x 5..7, y 2..4). The robot moves North, East, South or West
(-1 each; into a wall it stays) or tags (+10 and the end if the opponent is
in its cell, -10 otherwise). The opponent moves away from the robot's cell
before the robot's move: 0.4 along x away from the robot (0.2 each way when
they share a column), 0.4 along y likewise, 0.2 stays; a move into a wall
leaves it where it was. Discount 0.95. The robot knows its own cell and sees
the opponent only when they share one.

State row: ``[robot, opponent]``, the cells' indices. The default policy is
the DESPOT code's MODE-MDP: a node's scenarios, still in play, take the
fully observable game's best action at their most likely state (the
opponent's cell of largest summed weight among them), step, and part on what
the robot saw (:func:`rollout_group`). It reads the scenarios as a set, never
one scenario's hidden opponent, so its rollouts are a lower bound of the
sampled tree. The upper bound is the shortest-path one of the DESPOT code:
with d the distance to the opponent, d moves and a tag,
-(1 - gamma**d) / (1 - gamma) + 10 gamma**d. The robot's exact belief over the
opponent's cell is the episode's (:class:`TagBelief`), not the rows'.

Observation key: the robot's new cell, plus NUM_CELLS if it sees the opponent.
"""

from __future__ import annotations

import dataclasses

import numba as nb
import numpy as np

from leader.despot import importance
from leader.despot.episode import Problem
from leader.despot.model import Model

NORTH, EAST, SOUTH, WEST, TAG = range(5)
NUM_ACTIONS = 5
REWARD_MOVE = -1.0
REWARD_TAG = 10.0
REWARD_MISS = -10.0
DISCOUNT = 0.95
_DIRECTIONS = ((0, 1), (1, 0), (0, -1), (-1, 0))


def floor_cells() -> np.ndarray:
    """(29, 2) int64 (x, y) of every cell, in index order (by y, then x)."""
    cells = [(x, y) for y in range(2) for x in range(10)]
    cells += [(x, y) for y in range(2, 5) for x in range(5, 8)]
    return np.array(cells, dtype=np.int64)


NUM_CELLS = len(floor_cells())
STATE_DIM = 2
OBS_SEEN = NUM_CELLS  # added to the robot's cell when it sees the opponent

# The model's data, by index.
D_MOVE = 0  # (cells, actions) the robot's next cell
D_IN_CELLS = 1  # (robot, cell, j) cells the opponent reaches `cell` from
D_IN_PROB = 2  # (robot, cell, j) with these probabilities (zero-padded)
D_OPP_CDF = 3  # (robot, opponent, j) cumulative probabilities of its outcomes
D_DIST = 4  # (cells, cells) shortest-path distances
D_MDP_ACTION = 5  # (robot, opponent) the fully observable game's best action
D_OPP_CELLS = 6  # (robot, opponent, j) the outcomes' cells


def _tables(discount: float) -> tuple[np.ndarray, ...]:
    """The model's data: moves, opponent transitions, distances, MDP policy."""
    cells = floor_cells()
    index = {tuple(c): i for i, c in enumerate(cells)}
    n = len(cells)
    move = np.empty((n, NUM_ACTIONS), np.int64)
    for i, (x, y) in enumerate(cells):
        for a, (dx, dy) in enumerate(_DIRECTIONS):
            move[i, a] = index.get((x + dx, y + dy), i)
        move[i, TAG] = i

    # Opponent outcomes per (robot, opponent): up to five (cell, probability).
    opp_cells = np.zeros((n, n, 5), np.int64)
    opp_prob = np.zeros((n, n, 5))
    for r, (rx, ry) in enumerate(cells):
        for o, (ox, oy) in enumerate(cells):
            outcomes = []
            for axis, (own, other) in enumerate(((ox, rx), (oy, ry))):
                steps = ((1, 0.2), (-1, 0.2)) if own == other else ((1 if own > other else -1, 0.4),)
                for sign, p in steps:
                    target = (ox + sign, oy) if axis == 0 else (ox, oy + sign)
                    outcomes.append((index.get(target, o), p))
            outcomes.append((o, 0.2))
            for j, (c, p) in enumerate(outcomes):
                opp_cells[r, o, j] = c
                opp_prob[r, o, j] = p
    opp_cdf = np.cumsum(opp_prob, axis=2)
    opp_cdf[:, :, -1] = 2.0  # every uniform number in [0, 1) finds an outcome
    trans = np.zeros((n, n, n))  # trans[robot, opponent, next opponent]
    for j in range(5):
        for r in range(n):
            for o in range(n):
                trans[r, o, opp_cells[r, o, j]] += opp_prob[r, o, j]
    # The belief update gathers, for each cell, from the cells the opponent
    # reaches it from: in_cells[robot, cell, j] with in_prob the transition's
    # probability, zero-padded.
    width = int((trans > 0.0).sum(axis=1).max())
    in_cells = np.zeros((n, n, width), np.int64)
    in_prob = np.zeros((n, n, width))
    for r in range(n):
        for c in range(n):
            origins = np.flatnonzero(trans[r, :, c])
            in_cells[r, c, :len(origins)] = origins
            in_prob[r, c, :len(origins)] = trans[r, origins, c]

    # Shortest-path distances by breadth-first search.
    dist = np.full((n, n), -1, np.int64)
    for s in range(n):
        dist[s, s] = 0
        frontier = [s]
        while frontier:
            nxt = []
            for c in frontier:
                for a in range(4):
                    d = move[c, a]
                    if dist[s, d] < 0:
                        dist[s, d] = dist[s, c] + 1
                        nxt.append(d)
            frontier = nxt

    # Fully observable MDP by value iteration, for the default policy.
    value = np.zeros((n, n))
    same = np.eye(n, dtype=bool)
    for _ in range(2000):
        q = np.empty((NUM_ACTIONS, n, n))
        for a in range(NUM_ACTIONS):
            after = value[move[:, a]]  # after[r, o'] = value(robot's next cell, o')
            future = np.einsum("rop,rp->ro", trans, after)
            reward = REWARD_MOVE if a != TAG else np.where(same, REWARD_TAG, REWARD_MISS)
            q[a] = reward + discount * np.where(same & (a == TAG), 0.0, future)
        new = q.max(axis=0)
        done = np.max(np.abs(new - value)) < 1e-10
        value = new
        if done:
            break
    mdp_action = np.argmax(q, axis=0).astype(np.int64)
    # In the order of the D_* indices.
    return (move, in_cells, in_prob, opp_cdf, dist, mdp_action, opp_cells)


def _advance_belief(belief, robot, action, new_robot, seen, in_cells, in_prob):
    """The exact belief over the opponent's cell (normalised) after ``action``
    from ``robot``: the episode went on (so a tag missed), the opponent moved,
    and the robot saw it at ``new_robot`` or did not."""
    after = np.zeros(NUM_CELLS)
    if seen:
        after[new_robot] = 1.0
        return after
    before = belief.copy()
    if action == TAG:
        before[robot] = 0.0
    after = (in_prob[robot] * before[in_cells[robot]]).sum(axis=1)  # zero-padded sources
    after[new_robot] = 0.0
    total = after.sum()
    if total <= 0.0:  # the belief had ruled out the truth (only a malformed one): start afresh
        after = np.ones(NUM_CELLS)
        after[new_robot] = 0.0
        total = after.sum()
    return after / total


@nb.njit(cache=True, inline="always")
def _outcome(opp_cdf, robot, opponent, r):
    """The opponent's outcome that uniform ``r`` picks: the first whose cumulative probability
    exceeds r, counted without branches (the table's last entry is above every r)."""
    x = 0
    for i in range(opp_cdf.shape[2] - 1):
        x += r >= opp_cdf[robot, opponent, i]
    return x


@nb.njit(cache=True, inline="always")
def step(state, action, rand, data):
    robot = int(state[0])
    opponent = int(state[1])
    if action == TAG and robot == opponent:
        return REWARD_TAG, np.int64(robot + OBS_SEEN), True
    reward = REWARD_MISS if action == TAG else REWARD_MOVE
    new_opponent = data[D_OPP_CELLS][robot, opponent, _outcome(data[D_OPP_CDF], robot, opponent, rand)]
    new_robot = data[D_MOVE][robot, action]
    state[0] = new_robot
    state[1] = new_opponent
    return reward, np.int64(new_robot + OBS_SEEN if new_robot == new_opponent else new_robot), False


@nb.njit(cache=True, inline="always")
def default_action(state, depth, rand, data):
    """The default policy on a set of one scenario: the MDP policy's action at its state
    (the search rolls out a node's scenarios together: :func:`rollout_group`)."""
    return data[D_MDP_ACTION][int(state[0]), int(state[1])]


@nb.njit(cache=True)
def rollout_group(rows, members, m, ks, weights, depth, rand, prand, data, discount, rollout_depth, values):
    """The default policy's return for each of one node's scenarios (the
    search's ``rollout_group``): the C++ DESPOT's MODE-MDP rollout
    (``DefaultPolicy::RecursiveValue`` with ``ModeStatePolicy``).

    The scenarios still in play share the robot's cell and what it saw. At
    each step they take the MDP policy's action at their most likely state:
    the opponent's cell of largest summed weight, the first cell to reach the
    maximum in the scenarios' order winning ties, as the C++'s mode does. Each
    scenario then steps, and the survivors part on whether the robot sees the
    opponent; each part goes on alone, until ``rollout_depth`` steps. A part's
    scenarios have earned the same rewards so far, so a part carries its
    return, summed step by step as each scenario's own would be."""
    if m == 0:
        return 0
    opp_cdf = data[D_OPP_CDF]
    opp_cells = data[D_OPP_CELLS]
    move = data[D_MOVE]
    mdp_action = data[D_MDP_ACTION]
    # Position u of a part: member jj[u] as scenario kk[u], its opponent opp[u] and weight ww[u]; the
    # parts are ranges of positions, reordered as they split (s*: where the seen wait meanwhile).
    jj = np.empty(m, np.int64)
    kk = np.empty(m, np.int64)
    opp = np.empty(m, np.int64)
    ww = np.empty(m)
    sj = np.empty(m, np.int64)
    sk = np.empty(m, np.int64)
    sw = np.empty(m)
    mass = np.zeros(NUM_CELLS)
    for j in range(m):
        jj[j] = j
        kk[j] = ks[j]
        opp[j] = int(rows[members[j]][1])
        ww[j] = weights[ks[j]]
    steps = 0
    # Depth-first over the parts: (lo, hi, robot, t), the discount scale of step t and the return so far.
    stack = np.empty((rollout_depth + 2, 4), np.int64)
    scales = np.empty(rollout_depth + 2)
    sums = np.empty(rollout_depth + 2)
    stack[0, 0], stack[0, 1], stack[0, 2], stack[0, 3] = 0, m, int(rows[members[0]][0]), 0
    scales[0] = 1.0
    sums[0] = 0.0
    top = 1
    while top > 0:
        top -= 1
        lo, hi, robot, t = stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3]
        scale = scales[top]
        total = sums[top]
        if t == rollout_depth:
            for u in range(lo, hi):
                values[jj[u]] = total
            steps += (hi - lo) * rollout_depth
            continue
        mode = opp[lo]
        most = 0.0
        for u in range(lo, hi):
            o = opp[u]
            mass[o] += ww[u]
            if mass[o] > most:
                most = mass[o]
                mode = o
        for u in range(lo, hi):
            mass[opp[u]] = 0.0
        action = mdp_action[robot, mode]
        new_robot = move[robot, action]
        col = depth + t
        after = total + scale * (REWARD_MISS if action == TAG else REWARD_MOVE)
        # Step every member; the survivors part into [lo, split) unseen and [split, end) seen.
        end = lo
        seen = 0
        for u in range(lo, hi):
            o = opp[u]
            if action == TAG and robot == o:
                values[jj[u]] = total + scale * REWARD_TAG
                steps += t + 1
                continue
            k = kk[u]
            o = opp_cells[robot, o, _outcome(opp_cdf, robot, o, rand[k, col])]
            if o == new_robot:
                sj[seen] = jj[u]
                sk[seen] = k
                sw[seen] = ww[u]
                seen += 1
            else:
                jj[end] = jj[u]
                kk[end] = k
                opp[end] = o
                ww[end] = ww[u]
                end += 1
        split = end
        for u in range(seen):  # the unseen first, then the seen, each in its order
            jj[end] = sj[u]
            kk[end] = sk[u]
            opp[end] = new_robot
            ww[end] = sw[u]
            end += 1
        child_scale = scale * discount
        for part in range(2):  # the unseen part is popped first
            c_lo, c_hi = (split, end) if part == 0 else (lo, split)
            if c_hi > c_lo:
                stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3] = c_lo, c_hi, new_robot, t + 1
                scales[top] = child_scale
                sums[top] = after
                top += 1
    return steps


@nb.njit(cache=True, inline="always")
def upper_bound(state, depth, discount, data):
    d = data[D_DIST][int(state[0]), int(state[1])]
    moves = float(d) if discount == 1.0 else (1.0 - discount**d) / (1.0 - discount)
    return REWARD_MOVE * moves + REWARD_TAG * discount**d


def make_model(discount: float = DISCOUNT) -> Model:
    """The Tag model; ``discount`` shapes the default policy (the MDP's)."""
    return Model(
        name="tag",
        num_actions=NUM_ACTIONS,
        state_dim=STATE_DIM,
        step=step,
        default_action=default_action,
        upper_bound=upper_bound,
        rollout_group=rollout_group,
        set_policy=True,
        data=_tables(discount),
    )


@dataclasses.dataclass(frozen=True)
class TagBelief:
    """Exact belief: the robot's cell and a distribution over the opponent's."""

    robot: int
    opponent: np.ndarray
    """(NUM_CELLS,) probabilities."""
    data: tuple[np.ndarray, ...]

    def sample(self, num, rng, proposal=None):
        """State rows with the opponent drawn from ``proposal`` ((1, NUM_CELLS)
        probabilities, or None for the belief), weighted p/q."""
        values, weights = importance.sample_independent(self.opponent[None, :], num, rng,
                                                        proposal)
        rows = np.repeat(self.row(0)[None, :], num, axis=0)
        rows[:, 1] = values[:, 0]
        return rows, weights

    def row(self, opponent: int) -> np.ndarray:
        """A state row with the robot in its cell and the opponent in cell ``opponent``."""
        return np.array([self.robot, opponent], dtype=np.float64)

    def update(self, action, obs):
        seen = obs >= OBS_SEEN
        new_robot = int(obs - OBS_SEEN if seen else obs)
        belief = _advance_belief(self.opponent, self.robot, action, new_robot, seen,
                                 self.data[D_IN_CELLS], self.data[D_IN_PROB])
        return dataclasses.replace(self, robot=new_robot, opponent=belief)


def make_problem(max_steps: int = 90) -> Problem:
    """Episodes of Tag: robot and opponent in uniformly random cells; the robot
    knows its own and nothing of the opponent's."""
    model = make_model()

    def initial(rng: np.random.Generator):
        robot, opponent = rng.integers(NUM_CELLS, size=2)
        belief = TagBelief(int(robot), np.full(NUM_CELLS, 1.0 / NUM_CELLS), model.data)
        return belief.row(int(opponent)), belief

    return Problem(name="tag", model=model, discount=DISCOUNT, max_steps=max_steps,
                   initial=initial)
