"""Tag (Pineau, Gordon and Thrun 2003): catch an opponent that runs away.

The floor has 29 cells: a 10 x 2 corridor (x 0..9, y 0..1) with a 3 x 3 room
on top of it (x 5..7, y 2..4). The robot moves North, East, South or West
(-1 each; into a wall it stays) or tags (+10 and the end if the opponent is
in its cell, -10 otherwise). The opponent moves away from the robot's cell
before the robot's move: 0.4 along x away from the robot (0.2 each way when
they share a column), 0.4 along y likewise, 0.2 stays; a move into a wall
leaves it where it was. Discount 0.95. The robot knows its own cell and sees
the opponent only when they share one.

State row: ``[robot, opponent, flag, buffers[0..57]]``: the cells' indices,
then the robot's exact belief over the opponent's cell (unnormalised, in one of
two buffers: see :func:`_advance_belief`), which only depends on the robot's
actions and observations. Carrying it in the row lets the default
policy act on the belief, not on the hidden opponent: it moves along the MDP
policy towards the belief's most likely cell (the DESPOT code's MODE-MDP), so
its rollouts are a true lower bound. The upper bound is the shortest-path one
of the DESPOT code: with d the distance to the opponent, d moves and a tag,
-(1 - gamma**d) / (1 - gamma) + 10 gamma**d.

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
BELIEF_FLAG = 2  # which of the row's two belief buffers is current
B0 = 3  # first column of the belief buffers
STATE_DIM = B0 + 2 * NUM_CELLS
OBS_SEEN = NUM_CELLS  # added to the robot's cell when it sees the opponent

# The model's data, by index.
D_MOVE = 0  # (cells, actions) the robot's next cell
D_IN_CELLS = 1  # (robot, cell, j) cells the opponent reaches `cell` from
D_IN_PROB = 2  # (robot, cell, j) with these probabilities (zero-padded)
D_OPP_CDF = 3  # (robot, opponent, j) cumulative probabilities of its outcomes
D_DIST = 4  # (cells, cells) shortest-path distances
D_MDP_ACTION = 5  # (robot, opponent) the fully observable game's best action
D_OPP_CELLS = 6  # (robot, opponent, j) the outcomes' cells
# Scratch of :func:`rollout` (contents mean nothing between calls): the beliefs
# the default policy meets from one start belief, as a tree over what the
# robot saw.
D_MEMO_BELIEF = 7  # (MEMO_NODES, NUM_CELLS) a node's belief (unnormalised)
D_MEMO_INT = 8  # (MEMO_NODES, 4) robot, action (-1 until chosen), child unseen, child seen (-1: none)
D_MEMO_ROW = 9  # (STATE_DIM,) where a child's belief is worked out
D_MEMO_USED = 10  # (1,) nodes in use
MEMO_NODES = 1 << 12
M_ROBOT, M_ACTION, M_UNSEEN, M_SEEN = range(4)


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
    memo = (np.zeros((MEMO_NODES, n)), np.full((MEMO_NODES, 4), -1, np.int64), np.zeros(STATE_DIM),
            np.zeros(1, np.int64))
    # In the order of the D_* indices.
    return (move, in_cells, in_prob, opp_cdf, dist, mdp_action, opp_cells, *memo)


@nb.njit(cache=True, inline="always")
def _advance_belief(state, robot, action, new_robot, seen, in_cells, in_prob):
    """Advance the row's belief over the opponent past ``action`` from ``robot``:
    the episode went on (so a tag missed), the opponent moved, and the robot
    saw it at ``new_robot`` or did not.

    The belief is kept unnormalised (the policy only needs its mode) in one of
    two buffers of the row, ``state[BELIEF_FLAG]`` saying which; the update
    writes the other and flips the flag, so a step allocates nothing."""
    cur = B0 + NUM_CELLS * int(state[BELIEF_FLAG])
    nxt = B0 + NUM_CELLS * (1 - int(state[BELIEF_FLAG]))
    state[BELIEF_FLAG] = 1.0 - state[BELIEF_FLAG]
    if seen:
        state[nxt:nxt + NUM_CELLS] = 0.0
        state[nxt + new_robot] = 1.0
        return
    sources = in_cells[robot]
    probs = in_prob[robot]
    if action == TAG:
        state[cur + robot] = 0.0
    total = 0.0
    for c in range(NUM_CELLS):
        mass = 0.0
        for j in range(sources.shape[1]):  # padded with zero probabilities: no branch
            mass += probs[c, j] * state[cur + sources[c, j]]
        state[nxt + c] = mass
        total += mass
    total -= state[nxt + new_robot]
    state[nxt + new_robot] = 0.0
    if total <= 0.0:  # the row had ruled out the truth (only a malformed row): start afresh
        state[nxt:nxt + NUM_CELLS] = 1.0
        state[nxt + new_robot] = 0.0
    elif total < 1e-100:
        for c in range(NUM_CELLS):
            state[nxt + c] /= total


@nb.njit(cache=True, inline="always")
def _belief_view(state):
    """The row's current (unnormalised) belief buffer."""
    cur = B0 + NUM_CELLS * int(state[BELIEF_FLAG])
    return state[cur:cur + NUM_CELLS]


@nb.njit(cache=True, inline="always")
def step(state, action, rand, data):
    robot = int(state[0])
    opponent = int(state[1])
    if action == TAG and robot == opponent:
        return REWARD_TAG, np.int64(robot + OBS_SEEN), True
    reward = REWARD_MISS if action == TAG else REWARD_MOVE
    opp_cdf = data[D_OPP_CDF]
    j = 0
    while rand >= opp_cdf[robot, opponent, j]:
        j += 1
    new_opponent = data[D_OPP_CELLS][robot, opponent, j]
    new_robot = data[D_MOVE][robot, action]
    seen = new_robot == new_opponent
    _advance_belief(state, robot, action, new_robot, seen, data[D_IN_CELLS],
                    data[D_IN_PROB])
    state[0] = new_robot
    state[1] = new_opponent
    return reward, np.int64(new_robot + OBS_SEEN if seen else new_robot), False


@nb.njit(cache=True, inline="always")
def default_action(state, depth, rand, data):
    mdp_action = data[D_MDP_ACTION]
    robot = int(state[0])
    belief = _belief_view(state)
    mode = 0
    for c in range(1, belief.shape[0]):
        if belief[c] > belief[mode]:
            mode = c
    return mdp_action[robot, mode]


@nb.njit(cache=True, inline="always")
def _memo_action(beliefs, ints, mdp_action, node, robot):
    """The default policy's action at a memo node: the MDP policy's at the mode of the node's belief,
    chosen on first use and kept in the node."""
    action = ints[node, M_ACTION]
    if action < 0:
        mode = 0
        for c in range(1, NUM_CELLS):
            if beliefs[node, c] > beliefs[node, mode]:
                mode = c
        action = mdp_action[robot, mode]
        ints[node, M_ACTION] = action
    return action


@nb.njit(cache=True, inline="always")
def _memo_child(beliefs, ints, used, row, move, in_cells, in_prob, node, seen):
    """The memo node after ``node``'s action with the opponent seen or not
    (made on first use), or -1 where the memo is full."""
    if used[0] == MEMO_NODES:
        return -1
    child = used[0]
    used[0] = child + 1
    slot = M_SEEN if seen else M_UNSEEN
    robot, action = ints[node, M_ROBOT], ints[node, M_ACTION]
    new_robot = move[robot, action]
    # The step's own update, on a scratch row holding the node's belief.
    row[BELIEF_FLAG] = 0.0
    row[B0:B0 + NUM_CELLS] = beliefs[node]
    _advance_belief(row, robot, action, new_robot, seen, in_cells, in_prob)
    beliefs[child] = _belief_view(row)
    ints[child, M_ROBOT] = new_robot
    ints[child, M_ACTION] = -1
    ints[child, M_UNSEEN] = -1
    ints[child, M_SEEN] = -1
    ints[node, slot] = child
    return child


@nb.njit(cache=True, inline="always")
def _memo_root(state, beliefs, ints, used):
    """The memo's root for ``state``'s robot and belief; the memo starts afresh
    unless its root holds exactly those already."""
    belief = _belief_view(state)
    robot = int(state[0])
    same = used[0] > 0 and ints[0, M_ROBOT] == robot
    if same:
        for c in range(NUM_CELLS):
            if beliefs[0, c] != belief[c]:
                same = False
                break
    if not same:
        used[0] = 1
        beliefs[0] = belief
        ints[0, M_ROBOT] = robot
        ints[0, M_ACTION] = -1
        ints[0, M_UNSEEN] = -1
        ints[0, M_SEEN] = -1
    return 0


@nb.njit(cache=True, inline="always")
def rollout(state, depth, rand, prand, data, discount, rollout_depth):
    """The default policy's return, as ``default_action`` then ``step`` would
    give it, with the belief updates shared between calls.

    The policy's actions and the robot's cells depend only on the start belief
    and on when the robot saw the opponent, so every scenario rolled out from
    the same belief walks the same tree of beliefs; it is kept in the data's
    memo buffers, and only the opponent is stepped per scenario. Where the memo
    is full the rest of the rollout steps the state row itself."""
    opp_cdf = data[D_OPP_CDF]
    opp_cells = data[D_OPP_CELLS]
    move = data[D_MOVE]
    mdp_action = data[D_MDP_ACTION]
    beliefs = data[D_MEMO_BELIEF]
    ints = data[D_MEMO_INT]
    node = _memo_root(state, beliefs, ints, data[D_MEMO_USED])
    opponent = int(state[1])
    value = 0.0
    scale = 1.0
    for t in range(rollout_depth):
        col = depth + t
        robot = ints[node, M_ROBOT]
        action = _memo_action(beliefs, ints, mdp_action, node, robot)
        if action == TAG and robot == opponent:
            return value + scale * REWARD_TAG, t + 1
        reward = REWARD_MISS if action == TAG else REWARD_MOVE
        j = 0
        while rand[col] >= opp_cdf[robot, opponent, j]:
            j += 1
        opponent = opp_cells[robot, opponent, j]
        seen = move[robot, action] == opponent
        child = ints[node, M_SEEN if seen else M_UNSEEN]
        if child < 0:
            child = _memo_child(beliefs, ints, data[D_MEMO_USED], data[D_MEMO_ROW], move,
                                data[D_IN_CELLS], data[D_IN_PROB], node, seen)
        value += scale * reward
        scale *= discount
        if child < 0:  # memo full: go on with the row itself
            state[0] = robot
            state[1] = opponent
            state[BELIEF_FLAG] = 0.0
            state[B0:B0 + NUM_CELLS] = beliefs[node]
            _advance_belief(state, robot, action, move[robot, action], seen, data[D_IN_CELLS],
                            data[D_IN_PROB])
            state[0] = move[robot, action]
            for u in range(t + 1, rollout_depth):
                c2 = depth + u
                a2 = default_action(state, c2, prand[c2], data)
                r2, _, terminal = step(state, a2, rand[c2], data)
                value += scale * r2
                scale *= discount
                if terminal:
                    return value, u + 1
            return value, rollout_depth
        node = child
    return value, rollout_depth


@nb.njit(cache=True, inline="always")
def _same_information(a, b):
    """Whether rows ``a`` and ``b`` hold the same robot cell and belief (the default policy's input)."""
    if a[0] != b[0]:
        return False
    va, vb = _belief_view(a), _belief_view(b)
    for c in range(NUM_CELLS):
        if va[c] != vb[c]:
            return False
    return True


@nb.njit(cache=True)
def rollout_group(rows, members, m, ks, depth, rand, prand, data, discount, rollout_depth, values):
    """:func:`rollout` for the scenarios of one node at once (the search's ``rollout_group``):
    the same values, bit for bit, and the same steps.

    A node's scenarios share the robot's cell and belief, so at each step of
    the default policy they share its action, and they part only on whether
    the robot sees the opponent: the rollout walks the memo's tree of beliefs
    once, with the scenarios still in play at each of its nodes (the C++
    DESPOT's ``DefaultPolicy`` walks its particle sets so), and steps only
    each scenario's opponent. A scenario whose row holds other information is
    rolled out alone afterwards; where the memo is full, a node's scenarios go
    on one by one on their rows."""
    if m == 0:
        return 0
    opp_cdf = data[D_OPP_CDF]
    opp_cells = data[D_OPP_CELLS]
    move = data[D_MOVE]
    mdp_action = data[D_MDP_ACTION]
    beliefs = data[D_MEMO_BELIEF]
    ints = data[D_MEMO_INT]
    first = rows[members[0]]
    root = _memo_root(first, beliefs, ints, data[D_MEMO_USED])
    # perm[:g]: the group's members (indices into members), kept in partitions; opponent[j]: member j's.
    perm = np.empty(m, np.int64)
    opponent = np.empty(m, np.int64)
    alone = np.empty(m, np.int64)
    g = 0
    a = 0
    for j in range(m):
        values[j] = 0.0
        if j == 0 or _same_information(rows[members[j]], first):
            perm[g] = j
            opponent[j] = int(rows[members[j]][1])
            g += 1
        else:
            alone[a] = j
            a += 1
    steps = 0
    # Depth-first over the memo's nodes: (lo, hi, node, t) with the discount scale of step t.
    stack = np.empty((rollout_depth + 2, 4), np.int64)
    scales = np.empty(rollout_depth + 2)
    stack[0, 0], stack[0, 1], stack[0, 2], stack[0, 3] = 0, g, root, 0
    scales[0] = 1.0
    top = 1
    while top > 0:
        top -= 1
        lo, hi, node, t = stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3]
        scale = scales[top]
        if t == rollout_depth:
            steps += (hi - lo) * rollout_depth
            continue
        col = depth + t
        robot = ints[node, M_ROBOT]
        action = _memo_action(beliefs, ints, mdp_action, node, robot)
        new_robot = move[robot, action]
        reward = REWARD_MISS if action == TAG else REWARD_MOVE
        # Step every member; the survivors part into [lo, split) unseen and [split, end) seen.
        end = lo
        for u in range(lo, hi):
            j = perm[u]
            o = opponent[j]
            if action == TAG and robot == o:
                values[j] += scale * REWARD_TAG
                steps += t + 1
                continue
            values[j] += scale * reward
            r = rand[ks[j], col]
            x = 0
            while r >= opp_cdf[robot, o, x]:
                x += 1
            opponent[j] = opp_cells[robot, o, x]
            perm[end] = j
            end += 1
        split = lo
        for u in range(lo, end):  # stable: the unseen first
            j = perm[u]
            if opponent[j] != new_robot:
                alone[a + (split - lo)] = j  # scratch past the lone ones
                split += 1
        n_unseen = split - lo
        w = split
        for u in range(lo, end):
            j = perm[u]
            if opponent[j] == new_robot:
                alone[a + n_unseen + (w - split)] = j
                w += 1
        for u in range(end - lo):
            perm[lo + u] = alone[a + u]
        child_scale = scale * discount
        for seen in (True, False):  # the unseen partition is popped first
            c_lo, c_hi = (split, end) if seen else (lo, split)
            if c_lo == c_hi:
                continue
            child = ints[node, M_SEEN if seen else M_UNSEEN]
            if child < 0:
                child = _memo_child(beliefs, ints, data[D_MEMO_USED], data[D_MEMO_ROW], move,
                                    data[D_IN_CELLS], data[D_IN_PROB], node, seen)
            if child < 0:  # memo full: each member goes on with its own row, as rollout() does
                for u in range(c_lo, c_hi):
                    j = perm[u]
                    state = rows[members[j]]
                    state[0] = robot
                    state[1] = opponent[j]
                    state[BELIEF_FLAG] = 0.0
                    state[B0:B0 + NUM_CELLS] = beliefs[node]
                    _advance_belief(state, robot, action, new_robot, seen, data[D_IN_CELLS], data[D_IN_PROB])
                    state[0] = new_robot
                    k = ks[j]
                    value = values[j]
                    sc = child_scale
                    taken = rollout_depth
                    for v in range(t + 1, rollout_depth):
                        c2 = depth + v
                        a2 = default_action(state, c2, prand[k, c2], data)
                        r2, _, terminal = step(state, a2, rand[k, c2], data)
                        value += sc * r2
                        sc *= discount
                        if terminal:
                            taken = v + 1
                            break
                    values[j] = value
                    steps += taken
                continue
            stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3] = c_lo, c_hi, child, t + 1
            scales[top] = child_scale
            top += 1
    for x in range(a):
        j = alone[x]
        k = ks[j]
        value, s = rollout(rows[members[j]], depth, rand[k], prand[k], data, discount, rollout_depth)
        values[j] = value
        steps += s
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
        rollout=rollout,
        rollout_group=rollout_group,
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
        """A state row with this belief and the opponent in cell ``opponent``."""
        row = np.zeros(STATE_DIM)
        row[0] = self.robot
        row[1] = opponent
        row[B0:B0 + NUM_CELLS] = self.opponent
        return row

    def update(self, action, obs):
        seen = obs >= OBS_SEEN
        new_robot = int(obs - OBS_SEEN if seen else obs)
        row = self.row(0)
        _advance_belief(row, self.robot, action, new_robot, seen, self.data[D_IN_CELLS],
                        self.data[D_IN_PROB])
        belief = _belief_view(row).copy()
        return dataclasses.replace(self, robot=new_robot, opponent=belief / belief.sum())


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
