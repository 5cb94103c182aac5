"""Search kernels: root set-up, expansion, rollouts and anytime trials.

This file is a template, never imported as itself. :mod:`leader.despot.search`
copies it into a generated module, with the line marked ``# MODEL`` replaced by
imports of one model's ``step``, ``default_action``, ``upper_bound`` and, where it
has one, ``rollout``, so that
the search calls them directly (no function pointers, no dispatch) and numba
can cache the result on disk (its module docstring says why this way).

Scenarios: row ``k`` of ``root_states`` (K, state_dim) with ``weights[k]``, and
rows ``k`` of the random tables ``rand`` and ``prand`` (K, depth + rollout_depth):
``rand[k, t]`` drives the step at depth t, ``prand[k, t]`` the default policy's
choice there. An expanded node keeps its scenarios' states (``states``, as far
as the planner's ``state_memory_mb`` allows), so its children start one step
on from them; a node whose parent's are not kept replays its scenarios from
the root along its action path, which costs depth steps per scenario and
gives the same states.

Rollouts carried on (``reuse``, where the model's rollout is the search's own
loop on this data: :attr:`leader.despot.model.Model.rollout_reuse`). A leaf's
rollout as scenario k from depth d takes action a first, with the random
numbers of column d, and its child under (a, k) starts from the state that
step reached, at depth d + 1, where the child's rollout reads columns d + 1
on: the same steps, one column on. So a search that stores each leaf
scenario's rollout (its rewards, actions, steps and end state: the tree's
rollout store ``roll``, in the order of :attr:`leader.despot.tree.Tree.roll`)
gives such a child its rewards shifted by one and a single new step at the
end, summed in the same order as a fresh rollout would: the same
value, bit for bit, for one model step instead of ``rollout_depth``. An
expansion reaches one child per scenario this way (the action its rollout
took), so it saves about a third of its rollout steps. A step and a rollout
are functions of (state, depth, scenario) alone, so the store is also a memo
(``roll_memo``, an open-addressing table over the rows of this search, keyed
by the start state's bits, the depth and the scenario): two actions that
lead a scenario to the same state (the driving ego at its speed limit under
ACC and CUR, stopped under DEC and CUR) give one rollout, and the subtrees
under them one set of steps (``roll_known``, ``roll_next_*``: a row's steps
under each action). Leaves whose scenarios all have rows start from their
``roll_start`` instead of a step from their parent's states.
"""

import numba as nb
import numpy as np

from leader.despot import tree as T

_model_step = _model_default_action = _model_upper_bound = _model_rollout = _model_rollout_group = None  # MODEL

STATUS_BUDGET = 0  # ran the trials asked for
STATUS_GAP = 1  # the root gap fell under the target
STATUS_ROOM = 2  # a pending expansion needs room: grow the tree, then resume
STATUS_WORK = 3  # the work budget ran out before an expansion: resume when the clock allows


@nb.njit(cache=True, inline="always")
def _policy_rollout(row, depth, rand, prand, data, discount, rollout_depth):
    """(discounted return, steps) of the default policy from ``row`` at ``depth``
    (row is advanced in place), with one scenario's rows ``rand`` and ``prand``
    of the random tables: the rollout of every model without its own."""
    value = 0.0
    scale = 1.0
    for t in range(rollout_depth):
        col = depth + t
        action = _model_default_action(row, col, prand[col], data)
        reward, _, terminal = _model_step(row, action, rand[col], data)
        value += scale * reward
        scale *= discount
        if terminal:
            return value, t + 1
    return value, rollout_depth


if _model_rollout is None:
    _model_rollout = _policy_rollout


@nb.njit(cache=True, inline="always")
def _each_rollout(rows, members, m, ks, weights, depth, rand, prand, data, discount, rollout_depth, values):
    """One rollout per scenario: ``values[j]`` from ``rows[members[j]]`` as scenario ``ks[j]``; the
    steps taken in all (the group rollout of every model without its own)."""
    steps = 0
    for j in range(m):
        k = ks[j]
        value, s = _model_rollout(rows[members[j]], depth, rand[k], prand[k], data, discount, rollout_depth)
        values[j] = value
        steps += s
    return steps


if _model_rollout_group is None:
    _model_rollout_group = _each_rollout


@nb.njit(cache=True, inline="always")
def _rollout(row, depth, k, rand, prand, data, discount, rollout_depth, counts):
    """The default policy's discounted return from ``row`` at ``depth`` as
    scenario ``k`` (the model's own rollout where it has one); row may be
    overwritten. Adds its steps to ``counts[C_ROLLOUT_STEPS]``."""
    value, steps = _model_rollout(row, depth, rand[k], prand[k], data, discount, rollout_depth)
    counts[T.C_ROLLOUT_STEPS] += steps
    return value


@nb.njit(cache=True)
def _same_bits(x, y):
    """Whether the float64 rows ``x`` and ``y`` are equal bit for bit."""
    xb = x.view(np.uint64)
    yb = y.view(np.uint64)
    for c in range(xb.shape[0]):
        if xb[c] != yb[c]:
            return False
    return True


@nb.njit(cache=True)
def _memo_slot(memo, state, depth, k):
    """The first slot of the rollout memo for (state, depth, scenario k)."""
    h = np.uint64(0x9E3779B97F4A7C15) ^ np.uint64(depth * 1000003 + k)
    bits = state.view(np.uint64)
    for c in range(bits.shape[0]):
        h = (h ^ bits[c]) * np.uint64(0x100000001B3)
    h ^= h >> np.uint64(33)
    h *= np.uint64(0xFF51AFD7ED558CCD)
    h ^= h >> np.uint64(33)
    return np.int64(h & np.uint64(memo.shape[0] - 1))


@nb.njit(cache=True)
def _memo_find(roll, state, depth, k):
    """The rollout store's row of this search that started from ``state`` at ``depth`` as scenario
    ``k``, or -1 if none."""
    memo, meta, start = roll[7], roll[4], roll[5]
    if memo.shape[0] == 0:
        return -1
    j = _memo_slot(memo, state, depth, k)
    while memo[j] != 0:
        r = memo[j] - 1
        if meta[r, 2] == depth and meta[r, 3] == k and _same_bits(start[r], state):
            return r
        j = (j + 1) & (memo.shape[0] - 1)
    return -1


@nb.njit(cache=True)
def _new_roll_row(roll, counts, start, depth, k):
    """A row of the rollout store for a rollout from state ``start`` at ``depth`` as scenario ``k``
    (kept as its ``roll_start``, none of its children's steps known yet), or -1 where none is left."""
    if counts[T.C_ROLLS] >= roll[1].shape[0]:
        return -1
    r = counts[T.C_ROLLS]
    counts[T.C_ROLLS] = r + 1
    for c in range(start.shape[0]):
        roll[5][r, c] = start[c]
    roll[4][r, 2] = depth
    roll[4][r, 3] = k
    roll[8][r, :] = False
    return r


@nb.njit(cache=True)
def _memo_add(roll, r, value):
    """Row ``r``'s rollout is done, worth ``value``: into the memo."""
    if r < 0:
        return
    roll[6][r] = value
    memo = roll[7]
    if memo.shape[0] == 0:
        return
    j = _memo_slot(memo, roll[5][r], roll[4][r, 2], roll[4][r, 3])
    while memo[j] != 0:
        j = (j + 1) & (memo.shape[0] - 1)
    memo[j] = r + 1


@nb.njit(cache=True)
def _twin(seen, seen_done, seen_term, num_actions, a, i):
    """An action other than ``a`` whose step left scenario ``i`` in the state ``a``'s did, bit for
    bit, and whose rollout is done (``seen_done``); -1 if none."""
    for b in range(num_actions):
        if b == a or not seen_done[b, i] or seen_term[b, i]:
            continue
        if _same_bits(seen[b, i], seen[a, i]):
            return b
    return -1


@nb.njit(cache=True)
def _recorded_rollout(row, depth, k, rand, prand, data, discount, rollout_depth, roll, r):
    """The search's own rollout loop (:func:`_policy_rollout`) from ``row`` at ``depth`` as
    scenario ``k``, its steps written to row ``r`` of the rollout store (none where r < 0);
    ``row`` ends in the last state. Returns (discounted return, steps taken)."""
    roll_state, roll_reward, roll_action, roll_meta = roll[1], roll[2], roll[3], roll[4]
    value = 0.0
    scale = 1.0
    steps = rollout_depth
    terminal = False
    for t in range(rollout_depth):
        col = depth + t
        action = _model_default_action(row, col, prand[k, col], data)
        reward, _, done = _model_step(row, action, rand[k, col], data)
        if r >= 0:
            roll_reward[r, t] = reward
            roll_action[r, t] = action
        value += scale * reward
        scale *= discount
        if done:
            steps = t + 1
            terminal = True
            break
    if r >= 0:
        roll_meta[r, 0] = steps
        roll_meta[r, 1] = terminal
        if not terminal:
            for c in range(row.shape[0]):
                roll_state[r, c] = row[c]
    return value, steps


@nb.njit(cache=True)
def _shifted_rollout(row, depth, k, rand, prand, data, discount, rollout_depth, roll, p, r):
    """The rollout at ``depth`` as scenario ``k`` of a child whose parent's rollout (store row
    ``p``, from depth - 1) took the child's action first: its steps after the first, and one
    new step at the end where it had not ended, summed as :func:`_recorded_rollout` sums
    them (the same value); written to store row ``r`` (none where r < 0). ``row`` is scratch.
    Returns (discounted return, model steps taken: 0 or 1)."""
    roll_state, roll_reward, roll_action, roll_meta = roll[1], roll[2], roll[3], roll[4]
    steps = roll_meta[p, 0]
    terminal = roll_meta[p, 1] != 0
    value = 0.0
    scale = 1.0
    for t in range(steps - 1):
        reward = roll_reward[p, t + 1]
        if r >= 0:
            roll_reward[r, t] = reward
            roll_action[r, t] = roll_action[p, t + 1]
        value += scale * reward
        scale *= discount
    if terminal:
        if r >= 0:
            roll_meta[r, 0] = steps - 1
            roll_meta[r, 1] = True
        return value, 0
    for c in range(row.shape[0]):
        row[c] = roll_state[p, c]
    t = rollout_depth - 1
    col = depth + t
    action = _model_default_action(row, col, prand[k, col], data)
    reward, _, done = _model_step(row, action, rand[k, col], data)
    value += scale * reward
    if r >= 0:
        roll_reward[r, t] = reward
        roll_action[r, t] = action
        roll_meta[r, 0] = rollout_depth
        roll_meta[r, 1] = done
        if not done:
            for c in range(row.shape[0]):
                roll_state[r, c] = row[c]
    return value, 1


@nb.njit(cache=True)
def _rollout_values(states, depth, rand, prand, data, discount, rollout_depth):
    """Rollout value of every row of ``states`` (K, state_dim) as scenario k (tests)."""
    out = np.empty(states.shape[0])
    row = np.empty(states.shape[1])
    counts = np.zeros(T.NUM_COUNTS, np.int64)
    for k in range(states.shape[0]):
        row[:] = states[k]
        out[k] = _rollout(row, depth, k, rand, prand, data, discount, rollout_depth, counts)
    return out


@nb.njit(cache=True)
def _unit_work(states, depth, rand, prand, data, discount, rollout_depth, repeat, stepped, counts):
    """The profile's yardstick: ``repeat`` rollouts from every row of
    ``states``, by the policy stepped through the model (``stepped``) or by
    the model's own rollouts as the search calls them (every row one scenario
    of one node), their steps counted into ``counts`` (its caller times the
    call)."""
    n = states.shape[0]
    row = np.empty(states.shape[1])
    rows = np.empty_like(states)
    members = np.arange(n)
    weights = np.ones(n)
    values = np.empty(n)
    total = 0.0
    for _ in range(repeat):
        if stepped:
            for k in range(n):
                row[:] = states[k]
                value, steps = _policy_rollout(row, depth, rand[k], prand[k], data, discount,
                                               rollout_depth)
                counts[T.C_ROLLOUT_STEPS] += steps
                total += value
        else:
            rows[:] = states
            counts[T.C_ROLLOUT_STEPS] += _model_rollout_group(rows, members, n, members, weights, depth, rand,
                                                              prand, data, discount, rollout_depth, values)
            total += values.sum()
    return total


@nb.njit(cache=True)
def _unit_tree_rollouts(b_int, scen, states, weights, rand, prand, data, discount, rollout_depth, counts):
    """The profile's yardstick for a set policy: the rollouts of every expanded node of a
    search's tree whose states it kept, from those states at the node's depth with the
    search's random tables (the rollouts its leaves ran), their steps counted into
    ``counts`` (its caller times the call)."""
    total = 0.0
    for b in range(counts[T.C_BELIEF]):
        first = b_int[b, T.B_STATES]
        if first < 0 or b_int[b, T.B_FIRST_CHILD] < 0:
            continue
        n = b_int[b, T.B_SCEN_COUNT]
        start = b_int[b, T.B_SCEN_START]
        rows = states[first:first + n].copy()
        ks = np.empty(n, np.int64)
        for i in range(n):
            ks[i] = scen[start + i]
        values = np.empty(n)
        counts[T.C_ROLLOUT_STEPS] += _model_rollout_group(rows, np.arange(n), n, ks, weights, b_int[b, T.B_DEPTH],
                                                          rand, prand, data, discount, rollout_depth, values)
        total += values.sum()
    return total


@nb.njit(cache=True)
def _unit_bounds(states, depth, data, discount, repeat):
    """``repeat`` upper bounds of every row of ``states`` (timed by the profile)."""
    total = 0.0
    for _ in range(repeat):
        for k in range(states.shape[0]):
            total += _model_upper_bound(states[k], depth, discount, data)
    return total


@nb.njit(cache=True, inline="always")
def _copy_row(dst, i, src, j):
    """dst[i] = src[j], element by element (cheaper than a slice in the inner loops)."""
    for c in range(dst.shape[1]):
        dst[i, c] = src[j, c]


@nb.njit(cache=True)
def _keep(b_int, states, counts, b, rows, n):
    """Keep ``rows[:n]``, node ``b``'s scenarios' states, where rows are left."""
    first = counts[T.C_STORED]
    if first + n > states.shape[0]:
        return
    for i in range(n):
        _copy_row(states, first + i, rows, i)
    b_int[b, T.B_STATES] = first
    counts[T.C_STORED] = first + n


@nb.njit(cache=True, nogil=True)
def _init_root(b_int, b_float, scen, src, counts, root_states, weights, rand, prand, data,
               discount, lam, rollout_depth, roll, reuse):
    """Reset the tree to one root holding every scenario of positive weight (with ``reuse``,
    their rollouts kept in the rollout store ``roll``)."""
    counts[:] = 0
    if reuse:
        roll[7][:] = 0
    row = np.empty(root_states.shape[1])
    weight = 0.0
    default = 0.0
    utility = 0.0
    n = 0
    for k in range(root_states.shape[0]):
        w = weights[k]
        if w <= 0.0:
            continue
        scen[n] = k
        n += 1
        weight += w
        utility += w * _model_upper_bound(root_states[k], 0, discount, data)
        if reuse and rollout_depth > 0:
            row[:] = root_states[k]
            r = _new_roll_row(roll, counts, row, 0, k)
            roll[0][n - 1] = r
            value, steps = _recorded_rollout(row, 0, k, rand, prand, data, discount, rollout_depth, roll, r)
            _memo_add(roll, r, value)
            counts[T.C_ROLLOUT_STEPS] += steps
            default += w * value
    if not (reuse and rollout_depth > 0):  # the root's scenarios rolled out together, summed in their order
        work = root_states.copy()
        values = np.empty(n)
        counts[T.C_ROLLOUT_STEPS] += _model_rollout_group(work, scen[:n], n, scen[:n], weights, 0, rand, prand,
                                                          data, discount, rollout_depth, values)
        for i in range(n):
            default += weights[scen[i]] * values[i]
    b_int[0, T.B_PARENT] = -1
    b_int[0, T.B_DEPTH] = 0
    b_int[0, T.B_SCEN_START] = 0
    b_int[0, T.B_SCEN_COUNT] = n
    b_int[0, T.B_FIRST_CHILD] = -1
    b_int[0, T.B_OBS] = -1
    b_int[0, T.B_CLOSED] = 0
    b_int[0, T.B_STATES] = -1
    T._init_leaf(b_float, 0, weight, default, utility, lam)
    counts[T.C_BELIEF] = 1
    counts[T.C_SCEN] = n
    counts[T.C_BOUNDS] = n


@nb.njit(cache=True)
def _has_room(b_int, q_int, scen, counts, b, num_actions):
    """Whether the tables can take the expansion of ``b``; if not, write what it needs."""
    n = b_int[b, T.B_SCEN_COUNT]
    need_b = counts[T.C_BELIEF] + num_actions * n
    need_q = counts[T.C_ACTION] + num_actions
    need_s = counts[T.C_SCEN] + num_actions * n
    if need_b <= b_int.shape[0] and need_q <= q_int.shape[0] and need_s <= scen.shape[0]:
        return True
    counts[T.C_NEED_BELIEF] = need_b
    counts[T.C_NEED_ACTION] = need_q
    counts[T.C_NEED_SCEN] = need_s
    return False


_FEW_KEYS = 16  # up to this many distinct observations, group in passes instead of sorting


@nb.njit(cache=True)
def _group_by_key(live, m, obs, keys, grouped):
    """Reorder ``live[:m]`` by ``obs[live[j]]``, ascending and stable (equal keys
    keep their order), as a stable sort would; ``keys`` and ``grouped`` (at
    least m long) are scratch. With few distinct keys (the usual case) it
    makes one pass per key and allocates nothing."""
    d = 0
    for j in range(m):
        key = obs[live[j]]
        seen = False
        for u in range(d):
            if keys[u] == key:
                seen = True
                break
        if not seen:
            if d == _FEW_KEYS:
                d = -1
                break
            keys[d] = key
            d += 1
    if d < 0:
        for j in range(m):
            keys[j] = obs[live[j]]
        order = np.argsort(keys[:m], kind="mergesort")
        for j in range(m):
            grouped[j] = live[order[j]]
    else:
        for u in range(1, d):  # insertion sort of the few distinct keys
            key = keys[u]
            v = u - 1
            while v >= 0 and keys[v] > key:
                keys[v + 1] = keys[v]
                v -= 1
            keys[v + 1] = key
        n = 0
        for u in range(d):
            key = keys[u]
            for j in range(m):
                if obs[live[j]] == key:
                    grouped[n] = live[j]
                    n += 1
    live[:m] = grouped[:m]


@nb.njit(cache=True)
def _carried_rollouts(scen, counts, start, n, depth, base, rand, prand, data, num_actions, discount,
                      rollout_depth, roll, carried):
    """Every action's step and child rollout for the ``n`` scenarios (pool entries from ``start``,
    states ``base``) of a leaf at ``depth``, into ``carried`` = (seen (num_actions, K, state_dim):
    the states after each step; seen_reward, seen_obs, seen_term, seen_value (the child's
    rollout value), seen_row (its rollout store row, -1: none), seen_done (num_actions, K);
    row (state_dim,): scratch). A scenario whose state (its store row) was expanded before, in
    another node, takes the steps taken then. A scenario's rollout under the action its parent's
    rollout took first is carried on from that one (:func:`_shifted_rollout`), first; a child
    whose state another action's step or another node reached too (bit for bit, at the same depth
    as the same scenario) takes that rollout (:func:`_twin`, :func:`_memo_find`); the others
    roll out afresh, recorded."""
    seen, seen_reward, seen_obs, seen_term, seen_value, seen_row, seen_done, row = carried
    known, next_reward, next_obs, next_term, next_row = roll[8], roll[9], roll[10], roll[11], roll[12]
    for i in range(n):
        k = scen[start + i]
        p = roll[0][start + i]
        for a in range(num_actions):
            seen_done[a, i] = False
            if p >= 0 and known[p, a]:  # this state was expanded before (another node's): its steps
                seen_reward[a, i] = next_reward[p, a]
                seen_obs[a, i] = next_obs[p, a]
                seen_term[a, i] = next_term[p, a]
                if not next_term[p, a]:
                    r = next_row[p, a]
                    for c in range(base.shape[1]):
                        seen[a, i, c] = roll[5][r, c]
                    seen_value[a, i] = roll[6][r]
                    seen_row[a, i] = r
                    seen_done[a, i] = True
                    counts[T.C_MEMO] += 1
                counts[T.C_EXPAND_STEPS] -= 1
                continue
            for c in range(base.shape[1]):
                seen[a, i, c] = base[i, c]
            reward, o, terminal = _model_step(seen[a, i], a, rand[k, depth], data)
            seen_reward[a, i] = reward
            seen_obs[a, i] = o
            seen_term[a, i] = terminal
    for i in range(n):
        k = scen[start + i]
        p = roll[0][start + i]
        first = roll[3][p, 0] if p >= 0 else -1
        if first >= 0 and not seen_term[first, i] and not seen_done[first, i]:
            r = _memo_find(roll, seen[first, i], depth + 1, k)
            if r >= 0:
                seen_value[first, i] = roll[6][r]
                counts[T.C_MEMO] += 1
            else:
                r = _new_roll_row(roll, counts, seen[first, i], depth + 1, k)
                value, steps = _shifted_rollout(row, depth + 1, k, rand, prand, data, discount, rollout_depth,
                                                roll, p, r)
                _memo_add(roll, r, value)
                counts[T.C_SHIFTED] += 1
                counts[T.C_ROLLOUT_STEPS] += steps
                seen_value[first, i] = value
            seen_row[first, i] = r
            seen_done[first, i] = True
        for a in range(num_actions):
            if seen_done[a, i] or seen_term[a, i]:
                continue
            twin = _twin(seen, seen_done, seen_term, num_actions, a, i)
            r = -1 if twin >= 0 else _memo_find(roll, seen[a, i], depth + 1, k)
            if twin >= 0:
                seen_value[a, i] = seen_value[twin, i]
                seen_row[a, i] = seen_row[twin, i]
                counts[T.C_TWINS] += 1
            elif r >= 0:
                seen_value[a, i] = roll[6][r]
                seen_row[a, i] = r
                counts[T.C_MEMO] += 1
            else:
                for c in range(row.shape[0]):
                    row[c] = seen[a, i, c]
                r = _new_roll_row(roll, counts, row, depth + 1, k)
                value, steps = _recorded_rollout(row, depth + 1, k, rand, prand, data, discount,
                                                 rollout_depth, roll, r)
                _memo_add(roll, r, value)
                counts[T.C_ROLLOUT_STEPS] += steps
                seen_value[a, i] = value
                seen_row[a, i] = r
            seen_done[a, i] = True
        if p >= 0:  # this state's steps, for another node that reaches it
            for a in range(num_actions):
                if known[p, a] or not (seen_term[a, i] or seen_row[a, i] >= 0):
                    continue
                next_reward[p, a] = seen_reward[a, i]
                next_obs[p, a] = seen_obs[a, i]
                next_term[p, a] = seen_term[a, i]
                next_row[p, a] = seen_row[a, i]
                known[p, a] = True


@nb.njit(cache=True)
def _expand(b_int, b_float, q_int, q_float, scen, src, states, counts, b, root_states, weights,
            rand, prand, data, num_actions, discount, lam, rollout_depth, base, work, obs, term,
            live, path, keys, grouped, roll, reuse, carried):
    """Give leaf ``b`` one action node per action and, under each, one child per
    observation its scenarios produce; bound every child. With ``reuse`` its scenarios'
    states come from the rollout store ``roll`` where it has them, and the children's
    steps and rollouts from :func:`_carried_rollouts` (``carried``: its scratch). Needs the
    room that :func:`_has_room` checks."""
    n = b_int[b, T.B_SCEN_COUNT]
    start = b_int[b, T.B_SCEN_START]
    depth = b_int[b, T.B_DEPTH]
    group_k = np.empty(n, np.int64)  # a child's scenarios, and their rollout values
    group_v = np.empty(n)

    parent_rows = -1
    if depth > 0:
        q = b_int[b, T.B_PARENT]
        parent_rows = b_int[q_int[q, T.Q_PARENT], T.B_STATES]
    stored = reuse and depth > 0
    if stored:
        for i in range(n):
            if roll[0][start + i] < 0:
                stored = False
                break
    if depth == 0:
        for i in range(n):
            _copy_row(base, i, root_states, scen[start + i])
    elif stored:  # every scenario's state kept where its rollout started
        for i in range(n):
            _copy_row(base, i, roll[5], roll[0][start + i])
    elif parent_rows >= 0:  # the parent's states are kept: one step on from them
        a_in = q_int[b_int[b, T.B_PARENT], T.Q_ACTION]
        for i in range(n):
            _copy_row(base, i, states, parent_rows + src[start + i])
            _model_step(base[i], a_in, rand[scen[start + i], depth - 1], data)
        counts[T.C_REPLAY_STEPS] += n
    else:  # replay its scenarios from the root along its action path (deepest first)
        x = b
        for i in range(depth):
            q = b_int[x, T.B_PARENT]
            path[i] = q_int[q, T.Q_ACTION]
            x = q_int[q, T.Q_PARENT]
        for i in range(n):
            k = scen[start + i]
            _copy_row(base, i, root_states, k)
            for t in range(depth):
                _model_step(base[i], path[depth - 1 - t], rand[k, t], data)
        counts[T.C_REPLAY_STEPS] += n * depth
    _keep(b_int, states, counts, b, base, n)
    counts[T.C_EXPAND_STEPS] += n * num_actions
    seen, seen_reward, seen_obs, seen_term, seen_value, seen_row, seen_done, row = carried
    if reuse:
        _carried_rollouts(scen, counts, start, n, depth, base, rand, prand, data, num_actions, discount,
                          rollout_depth, roll, carried)

    scale = discount**depth
    child_scale = scale * discount
    first_q = counts[T.C_ACTION]
    for a in range(num_actions):
        q = counts[T.C_ACTION]
        counts[T.C_ACTION] = q + 1
        step_sum = 0.0
        m = 0
        if reuse:  # the steps taken already
            for i in range(n):
                k = scen[start + i]
                for c in range(work.shape[1]):
                    work[i, c] = seen[a, i, c]
                step_sum += weights[k] * seen_reward[a, i]
                obs[i] = seen_obs[a, i]
                term[i] = seen_term[a, i]
                if not seen_term[a, i]:
                    live[m] = i
                    m += 1
        else:
            for i in range(n):
                k = scen[start + i]
                _copy_row(work, i, base, i)
                reward, o, terminal = _model_step(work[i], a, rand[k, depth], data)
                step_sum += weights[k] * reward
                obs[i] = o
                term[i] = terminal
                if not terminal:
                    live[m] = i
                    m += 1
        # Group the surviving scenarios by observation, in key order; the common
        # case of one observation for all keeps the scenarios' order.
        same = True
        for j in range(1, m):
            if obs[live[j]] != obs[live[0]]:
                same = False
                break
        if not same:
            _group_by_key(live, m, obs, keys, grouped)

        step = scale * step_sum - lam
        q_int[q, T.Q_PARENT] = b
        q_int[q, T.Q_ACTION] = a
        q_int[q, T.Q_FIRST_CHILD] = counts[T.C_BELIEF]
        q_int[q, T.Q_NUM_CHILDREN] = 0
        lower = step
        upper = step
        utility = step + lam
        j = 0
        while j < m:
            key = obs[live[j]]
            c = counts[T.C_BELIEF]
            counts[T.C_BELIEF] = c + 1
            c_start = counts[T.C_SCEN]
            weight = 0.0
            default = 0.0
            bound = 0.0
            j0 = j
            while j < m and obs[live[j]] == key:
                i = live[j]
                k = scen[start + i]
                scen[counts[T.C_SCEN]] = k
                src[counts[T.C_SCEN]] = i
                counts[T.C_SCEN] += 1
                w = weights[k]
                weight += w
                bound += w * _model_upper_bound(work[i], depth + 1, discount, data)
                group_k[j - j0] = k
                counts[T.C_BOUNDS] += 1
                j += 1
            # The child's rollouts together (work's rows are not read again before the next
            # action refills them), summed in the scenarios' order.
            if reuse:
                for u in range(j - j0):
                    i = live[j0 + u]
                    group_v[u] = seen_value[a, i]
                    roll[0][c_start + u] = seen_row[a, i]
            else:
                counts[T.C_ROLLOUT_STEPS] += _model_rollout_group(work, live[j0:j], j - j0, group_k, weights,
                                                                  depth + 1, rand, prand, data, discount,
                                                                  rollout_depth, group_v)
            for u in range(j - j0):
                default += weights[group_k[u]] * group_v[u]
            b_int[c, T.B_PARENT] = q
            b_int[c, T.B_DEPTH] = depth + 1
            b_int[c, T.B_SCEN_START] = c_start
            b_int[c, T.B_SCEN_COUNT] = counts[T.C_SCEN] - c_start
            b_int[c, T.B_FIRST_CHILD] = -1
            b_int[c, T.B_OBS] = key
            b_int[c, T.B_CLOSED] = 0
            b_int[c, T.B_STATES] = -1
            T._init_leaf(b_float, c, weight, child_scale * default, child_scale * bound, lam)
            lower += b_float[c, T.B_LOWER]
            upper += b_float[c, T.B_UPPER]
            utility += b_float[c, T.B_UTILITY]
            q_int[q, T.Q_NUM_CHILDREN] += 1
        q_float[q, T.Q_STEP] = step
        q_float[q, T.Q_LOWER] = lower
        q_float[q, T.Q_UPPER] = upper
        q_float[q, T.Q_UTILITY] = utility
    b_int[b, T.B_FIRST_CHILD] = first_q
    counts[T.C_EXPANSIONS] += 1


@nb.njit(cache=True, nogil=True)
def _run_trials(b_int, b_float, q_int, q_float, scen, src, states, counts, root_states,
                weights, rand, prand, data, num_actions, depth_limit, rollout_depth, discount, xi, lam,
                target_gap, max_trials, max_work, hard_work, resume, roll, reuse):
    """Run up to ``max_trials`` trials (Ye et al. 2017, Explore and Backup).

    A trial descends from the root along the action of highest upper bound and
    the observation of largest weighted excess uncertainty, expanding leaves,
    until the depth limit, a node not worth exploring, or a pruned node; then
    it backs up the path.

    Work is counted in scenarios expanded (an expansion of a node with n
    scenarios costs n). The kernel stops before an expansion, mid-trial if need
    be, once ``max_work`` is spent (after at least one expansion) or where the
    expansion would pass ``hard_work``; so the caller reads the clock between
    expansions rather than between whole trials, and never starts one it has
    no time left for. With ``reuse`` the rollouts are carried on from the parents'
    (the module says when that is allowed) in the rollout store ``roll``, which
    :func:`_init_root` started with the same ``reuse``.

    Returns (status, trials run, node to resume at or -1, work done): with
    STATUS_ROOM or STATUS_WORK the caller calls again with ``resume`` (after
    growing the tables, for ROOM), which finishes the interrupted trial as if
    nothing had happened, or backs up the path from ``resume`` to give up.
    """
    num_scen = root_states.shape[0]
    dim = root_states.shape[1]
    base = np.empty((num_scen, dim))
    work = np.empty((num_scen, dim))
    obs = np.empty(num_scen, np.int64)
    term = np.empty(num_scen, np.bool_)
    live = np.empty(num_scen, np.int64)
    keys = np.empty(num_scen, np.int64)
    grouped = np.empty(num_scen, np.int64)
    path = np.empty(depth_limit + 1, np.int64)
    na = num_actions if reuse else 0
    carried = (np.empty((na, num_scen, dim)), np.empty((na, num_scen)), np.empty((na, num_scen), np.int64),
               np.zeros((na, num_scen), np.bool_), np.empty((na, num_scen)), np.empty((na, num_scen), np.int64),
               np.zeros((na, num_scen), np.bool_), np.empty(dim))
    done = 0
    spent = 0
    while done < max_trials:
        if resume >= 0:
            cur = resume
            resume = -1
            checked = True
        else:
            if T._gap(b_float, 0) <= target_gap:
                return STATUS_GAP, done, -1, spent
            cur = 0
            checked = False
        while True:
            depth = b_int[cur, T.B_DEPTH]
            if not checked:
                if depth >= depth_limit:
                    T._close(b_int, b_float, cur)
                    break
                if T._prune(b_int, b_float, q_int, q_float, cur, num_actions, lam):
                    break
                if cur != 0 and T._weu(b_float, cur, xi) <= 0.0:
                    break
            checked = False
            if b_int[cur, T.B_FIRST_CHILD] < 0:
                n = b_int[cur, T.B_SCEN_COUNT]
                if (spent > 0 and spent + n > max_work) or spent + n > hard_work:
                    return STATUS_WORK, done, cur, spent
                if not _has_room(b_int, q_int, scen, counts, cur, num_actions):
                    return STATUS_ROOM, done, cur, spent
                spent += n
                _expand(b_int, b_float, q_int, q_float, scen, src, states, counts, cur,
                        root_states, weights, rand, prand, data, num_actions, discount, lam, rollout_depth,
                        base, work, obs, term, live, path, keys, grouped, roll, reuse, carried)
            q = T._best_upper_action(b_int, q_float, cur, num_actions)
            nxt = T._best_weu_child(q_int, b_float, q, xi)
            if nxt < 0:
                break
            cur = nxt
        if b_int[cur, T.B_DEPTH] > counts[T.C_MAX_DEPTH]:
            counts[T.C_MAX_DEPTH] = b_int[cur, T.B_DEPTH]
        T._backup(b_int, b_float, q_int, q_float, cur, num_actions, lam)
        done += 1
        counts[T.C_TRIALS] += 1
    return STATUS_BUDGET, done, -1, spent
