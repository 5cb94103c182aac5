"""The DESPOT tree in preallocated arrays, and the kernels that update one node.

Two kinds of node alternate: belief nodes (a set of scenarios sharing one
action-observation history) and action nodes (one action taken at a belief
node). Each kind is a pair of row-major tables, one int64 and one float64, a
row per node with the columns named below. A belief node's scenarios are a
contiguous run of the scenario pool ``scen``; its action nodes are
``first_child + a`` for every action ``a``; an action node's children are
contiguous too. Values are weighted sums: a node's bound is the sum over its
scenarios of weight times discount**depth times the scenario's value, so the
root's bounds are expectations (the weights sum to one there).

Regularised bounds (Ye et al., JAIR 2017): every action node is charged
``lam``; ``LOWER`` and ``UPPER`` are regularised, ``UTILITY`` is the upper bound
without the charge, which pruning compares with the default policy's value.
"""

from __future__ import annotations

import numba as nb
import numpy as np

# Belief node, int64 columns.
B_PARENT = 0  # parent action node, -1 at the root
B_DEPTH = 1  # steps from the root
B_SCEN_START = 2  # first entry in the scenario pool
B_SCEN_COUNT = 3  # number of scenarios
B_FIRST_CHILD = 4  # first action node, -1 while the node is a leaf
B_OBS = 5  # observation key on the edge from the parent
B_CLOSED = 6  # 1 once the node is a leaf for good (depth limit or pruned)
B_STATES = 7  # first row of its scenarios' states in ``Tree.states`` once expanded, -1 if not kept
NUM_B_INT = 8

# Belief node, float64 columns.
B_WEIGHT = 0  # sum of the scenarios' weights
B_DEFAULT = 1  # l0: the default policy's weighted, discounted value
B_LOWER = 2  # regularised lower bound
B_UPPER = 3  # regularised upper bound
B_UTILITY = 4  # upper bound without regularisation
NUM_B_FLOAT = 5

# Action node, int64 columns.
Q_PARENT = 0  # belief node it hangs from
Q_ACTION = 1
Q_FIRST_CHILD = 2  # first child belief node
Q_NUM_CHILDREN = 3
NUM_Q_INT = 4

# Action node, float64 columns.
Q_STEP = 0  # weighted, discounted immediate reward, minus lam
Q_LOWER = 1
Q_UPPER = 2
Q_UTILITY = 3
NUM_Q_FLOAT = 4

# Counters, one int64 array per tree.
C_BELIEF = 0  # belief nodes in use
C_ACTION = 1  # action nodes in use
C_SCEN = 2  # scenario-pool entries in use
C_TRIALS = 3
C_EXPANSIONS = 4
C_MAX_DEPTH = 5
C_NEED_BELIEF = 6  # capacity a pending expansion needs, set when a kernel stops for room
C_NEED_ACTION = 7
C_NEED_SCEN = 8
# Work by phase, for the profile (model calls; they change no decision).
C_REPLAY_STEPS = 9  # model steps replaying a node's scenarios from the root before its expansion
C_EXPAND_STEPS = 10  # model steps of the expansions themselves (one per scenario and action)
C_ROLLOUT_STEPS = 11  # default-policy steps of the leaves' lower bounds
C_BOUNDS = 12  # upper-bound calls
C_STORED = 13  # rows of ``Tree.states`` in use
C_ROLLS = 14  # rows of the rollout store (``Tree.roll_state`` ...) in use
C_SHIFTED = 15  # rollouts taken from the parent's stored one, one step on
C_TWINS = 16  # rollouts taken from a sibling whose scenario's state is the same, bit for bit
C_MEMO = 17  # steps and rollouts taken from another node's scenario of the same state, depth and scenario
NUM_COUNTS = 18


class Tree:
    """Preallocated node tables; :meth:`reserve` grows them by doubling.

    ``states`` (max_state_rows, state_dim) keeps the states of every expanded
    node's scenarios (in the order of its pool entries, from row
    ``B_STATES``) while rows are left, and ``src``, beside the scenario pool,
    each entry's position among its parent's scenarios; so a node's states
    are its parent's, one step on, instead of a replay of its scenarios from
    the root (which nodes under a parent without kept states still do: the
    same states either way). The rows are allocated at once but touched only
    as they fill.

    The rollout store keeps, while rows are left, each leaf scenario's
    default-policy rollout: ``roll_row`` beside the scenario pool names an
    entry's row (-1: none), whose ``roll_reward`` and ``roll_action``
    (max_roll_rows, rollout_depth) hold the rewards and actions of its steps,
    ``roll_meta`` (max_roll_rows, 4) the steps taken and whether the last was
    terminal, ``roll_start`` the state it started from (the scenario's state at
    its node) and ``roll_state`` the state it ended in. A child reached by the
    action the rollout took first continues it one step on instead of rolling
    out afresh, and a leaf whose scenarios all have rows starts its expansion
    from their ``roll_start``. ``roll_meta`` also holds each row's depth and
    scenario, ``roll_value`` its rollout's value; ``roll_memo`` (a power of two
    of slots, at least twice the rows) finds a row by (start state, depth,
    scenario), and ``roll_known``, ``roll_next_reward``, ``roll_next_obs``,
    ``roll_next_term``, ``roll_next_row`` (max_roll_rows, num_actions) hold the
    steps from a row's state once taken (the same values: see
    :mod:`leader.despot._kernels`).
    """

    def __init__(self, belief_capacity: int, num_actions: int, num_scenarios: int,
                 state_dim: int = 1, max_state_rows: int = 0, max_roll_rows: int = 0,
                 rollout_depth: int = 0) -> None:
        self.b_int = np.full((belief_capacity, NUM_B_INT), -1, np.int64)
        self.b_float = np.zeros((belief_capacity, NUM_B_FLOAT), np.float64)
        action_capacity = max(belief_capacity, num_actions)
        self.q_int = np.full((action_capacity, NUM_Q_INT), -1, np.int64)
        self.q_float = np.zeros((action_capacity, NUM_Q_FLOAT), np.float64)
        self.scen = np.full(max(belief_capacity, num_scenarios), -1, np.int32)
        self.counts = np.zeros(NUM_COUNTS, np.int64)
        self.src = np.full(self.scen.shape[0], -1, np.int32)
        self.states = np.empty((max_state_rows, state_dim))
        self.roll_row = np.full(self.scen.shape[0], -1, np.int32)
        self.roll_state = np.empty((max_roll_rows, state_dim))
        self.roll_reward = np.empty((max_roll_rows, rollout_depth))
        self.roll_action = np.empty((max_roll_rows, rollout_depth), np.int64)
        self.roll_meta = np.empty((max_roll_rows, 4), np.int64)
        self.roll_start = np.empty((max_roll_rows, state_dim))
        self.roll_value = np.empty(max_roll_rows)
        slots = 1 << (2 * max_roll_rows - 1).bit_length() if max_roll_rows else 0
        self.roll_memo = np.zeros(slots, np.int64)
        self.roll_known = np.zeros((max_roll_rows, num_actions), np.bool_)
        self.roll_next_reward = np.empty((max_roll_rows, num_actions))
        self.roll_next_obs = np.empty((max_roll_rows, num_actions), np.int64)
        self.roll_next_term = np.empty((max_roll_rows, num_actions), np.bool_)
        self.roll_next_row = np.empty((max_roll_rows, num_actions), np.int64)

    @staticmethod
    def roll_rows_in(memory_mb: float, state_dim: int, rollout_depth: int, num_actions: int) -> int:
        """How many rows of the rollout store fit in ``memory_mb`` MiB (about 8 bytes per number of a row)."""
        row_bytes = 8 * (2 * state_dim + 2 * rollout_depth + 8 + 5 * num_actions)
        return int(memory_mb * 2**20 // row_bytes)

    @property
    def roll(self) -> tuple:
        """The rollout store as the kernels take it: (roll_row, roll_state, roll_reward, roll_action,
        roll_meta, roll_start, roll_value, roll_memo, roll_known, roll_next_reward, roll_next_obs,
        roll_next_term, roll_next_row)."""
        return (self.roll_row, self.roll_state, self.roll_reward, self.roll_action, self.roll_meta, self.roll_start,
                self.roll_value, self.roll_memo, self.roll_known, self.roll_next_reward, self.roll_next_obs,
                self.roll_next_term, self.roll_next_row)

    @property
    def num_belief(self) -> int:
        return int(self.counts[C_BELIEF])

    @property
    def num_action(self) -> int:
        return int(self.counts[C_ACTION])

    def reset(self) -> None:
        """Forget all nodes, keep the memory."""
        self.counts[:] = 0

    def reserve_scenarios(self, num_scenarios: int) -> None:
        """Make the scenario pool hold at least a root of ``num_scenarios``."""
        if self.scen.shape[0] < num_scenarios:
            self.scen = _grown(self.scen, num_scenarios, -1)
            self.src = _grown(self.src, num_scenarios, -1)
            self.roll_row = _grown(self.roll_row, num_scenarios, -1)

    def reserve(self, max_belief: int) -> bool:
        """Grow every table short of what ``counts`` says is needed.

        Returns False, changing nothing, where the belief table would pass
        ``max_belief`` rows.
        """
        need_b = int(self.counts[C_NEED_BELIEF])
        if need_b > max_belief:
            return False
        self.b_int = _grown(self.b_int, need_b, -1, max_belief)
        self.b_float = _grown(self.b_float, need_b, 0.0, max_belief)
        need_q = int(self.counts[C_NEED_ACTION])
        self.q_int = _grown(self.q_int, need_q, -1)
        self.q_float = _grown(self.q_float, need_q, 0.0)
        self.scen = _grown(self.scen, int(self.counts[C_NEED_SCEN]), -1)
        self.src = _grown(self.src, int(self.counts[C_NEED_SCEN]), -1)
        self.roll_row = _grown(self.roll_row, int(self.counts[C_NEED_SCEN]), -1)
        return True

    def snapshot(self) -> dict[str, np.ndarray]:
        """Copies of the used part of every table (for comparing trees)."""
        nb_, nq = self.num_belief, self.num_action
        return {
            "b_int": self.b_int[:nb_].copy(),
            "b_float": self.b_float[:nb_].copy(),
            "q_int": self.q_int[:nq].copy(),
            "q_float": self.q_float[:nq].copy(),
            "scen": self.scen[: int(self.counts[C_SCEN])].copy(),
            "counts": self.counts[:C_MAX_DEPTH + 1].copy(),
        }


def _grown(table: np.ndarray, need: int, fill, cap: int | None = None) -> np.ndarray:
    size = table.shape[0]
    if need <= size:
        return table
    new_size = size
    while new_size < need:
        new_size *= 2
    if cap is not None:
        new_size = min(new_size, cap)
    out = np.full((new_size,) + table.shape[1:], fill, table.dtype)
    out[:size] = table
    return out


@nb.njit(cache=True)
def _gap(b_float, b):
    return b_float[b, B_UPPER] - b_float[b, B_LOWER]


@nb.njit(cache=True)
def _weu(b_float, b, xi):
    """Weighted excess uncertainty: gap(b) - xi * weight(b) * gap(root)."""
    return _gap(b_float, b) - xi * b_float[b, B_WEIGHT] * _gap(b_float, 0)


@nb.njit(cache=True)
def _init_leaf(b_float, b, weight, default, utility, lam):
    """Bounds of a new leaf: the default policy below, the heuristic above.

    A leaf that is expanded later pays lam for its action node, so its
    regularised upper bound is utility - lam, but never under the default
    policy, which costs nothing."""
    b_float[b, B_WEIGHT] = weight
    b_float[b, B_DEFAULT] = default
    b_float[b, B_LOWER] = default
    b_float[b, B_UPPER] = max(default, utility - lam)
    b_float[b, B_UTILITY] = max(default, utility)


@nb.njit(cache=True)
def _update_belief(b_int, b_float, q_float, b, num_actions):
    """Back up a belief node from its action nodes (a no-op on leaves).

    lower = max(l0, max_a lower(a)), upper and utility alike; bounds only
    tighten (lower never falls, upper never rises)."""
    first = b_int[b, B_FIRST_CHILD]
    if first < 0 or b_int[b, B_CLOSED] != 0:
        return
    default = b_float[b, B_DEFAULT]
    lower = default
    upper = default
    utility = default
    for a in range(num_actions):
        q = first + a
        lower = max(lower, q_float[q, Q_LOWER])
        upper = max(upper, q_float[q, Q_UPPER])
        utility = max(utility, q_float[q, Q_UTILITY])
    b_float[b, B_LOWER] = max(b_float[b, B_LOWER], lower)
    b_float[b, B_UPPER] = min(b_float[b, B_UPPER], upper)
    b_float[b, B_UTILITY] = min(b_float[b, B_UTILITY], utility)


@nb.njit(cache=True)
def _update_action(q_int, q_float, b_float, q, lam):
    """Back up an action node: its step reward plus the sum over its children."""
    step = q_float[q, Q_STEP]
    lower = step
    upper = step
    utility = step + lam
    first = q_int[q, Q_FIRST_CHILD]
    for c in range(first, first + q_int[q, Q_NUM_CHILDREN]):
        lower += b_float[c, B_LOWER]
        upper += b_float[c, B_UPPER]
        utility += b_float[c, B_UTILITY]
    q_float[q, Q_LOWER] = max(q_float[q, Q_LOWER], lower)
    q_float[q, Q_UPPER] = min(q_float[q, Q_UPPER], upper)
    q_float[q, Q_UTILITY] = min(q_float[q, Q_UTILITY], utility)


@nb.njit(cache=True)
def _backup(b_int, b_float, q_int, q_float, b, num_actions, lam):
    """Update every node on the path from belief node ``b`` up to the root."""
    while True:
        _update_belief(b_int, b_float, q_float, b, num_actions)
        q = b_int[b, B_PARENT]
        if q < 0:
            return
        _update_action(q_int, q_float, b_float, q, lam)
        b = q_int[q, Q_PARENT]


@nb.njit(cache=True)
def _close(b_int, b_float, b):
    """Make ``b`` a leaf for good, worth its default policy."""
    value = b_float[b, B_DEFAULT]
    b_float[b, B_LOWER] = value
    b_float[b, B_UPPER] = value
    b_float[b, B_UTILITY] = value
    b_int[b, B_CLOSED] = 1


@nb.njit(cache=True)
def _is_blocked(b_int, b_float, q_int, x, lam):
    """Whether some node y on the path from x to the root (x included) gains
    nothing from a policy reaching x: utility(y) - lam * l(y, x) <= l0(y), where
    l(y, x) counts the belief nodes from y down to x."""
    depth_x = b_int[x, B_DEPTH]
    y = x
    while True:
        nodes = depth_x - b_int[y, B_DEPTH] + 1
        if b_float[y, B_UTILITY] - lam * nodes <= b_float[y, B_DEFAULT]:
            return True
        q = b_int[y, B_PARENT]
        if q < 0:
            return False
        y = q_int[q, Q_PARENT]


@nb.njit(cache=True)
def _prune(b_int, b_float, q_int, q_float, b, num_actions, lam):
    """Close ``b`` and its blocked ancestors (Ye et al. 2017, Prune); True if
    ``b`` was blocked. A no-op without regularisation. The root is never
    closed: the search must answer with one of its actions."""
    if lam <= 0.0:
        return False
    blocked = False
    x = b
    while x != 0 and _is_blocked(b_int, b_float, q_int, x, lam):
        blocked = True
        _close(b_int, b_float, x)
        q = b_int[x, B_PARENT]
        if q < 0:
            break
        x = q_int[q, Q_PARENT]
    if blocked:
        _backup(b_int, b_float, q_int, q_float, b, num_actions, lam)
    return blocked


@nb.njit(cache=True)
def _best_upper_action(b_int, q_float, b, num_actions):
    """The action node of ``b`` with the highest upper bound (first on ties)."""
    first = b_int[b, B_FIRST_CHILD]
    best = first
    for q in range(first + 1, first + num_actions):
        if q_float[q, Q_UPPER] > q_float[best, Q_UPPER]:
            best = q
    return best


@nb.njit(cache=True)
def _best_weu_child(q_int, b_float, q, xi):
    """The child of action node ``q`` with the largest WEU (first on ties), -1 if none."""
    first = q_int[q, Q_FIRST_CHILD]
    count = q_int[q, Q_NUM_CHILDREN]
    best = -1
    best_weu = -np.inf
    for c in range(first, first + count):
        weu = _weu(b_float, c, xi)
        if weu > best_weu:
            best_weu = weu
            best = c
    return best
