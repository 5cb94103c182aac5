"""IS-DESPOT search: the planner, its answer, and how it is compiled per model.

:class:`Planner` holds a model, a :class:`~leader.despot.config.PlannerConfig`
and a preallocated :class:`~leader.despot.tree.Tree`; :meth:`Planner.search`
takes K start states with their normalised importance weights and a
``numpy.random.Generator``, draws the K x (depth + rollout_depth) random tables
from it, and runs anytime trials until the budget is spent.

Compiling against a model. The search calls the model's numba functions in
its innermost loops, so they must be known when the search compiles. Three
ways were tried (numba 0.68):

- a closure over the model's dispatchers: numba compiles it but never finds
  it in its cache, so every process pays the full compile;
- the model's functions as first-class arguments: the dispatcher becomes part
  of the argument types, and the cache misses on every run as well;
- a generated module (this one): the template :mod:`leader.despot._kernels`
  is copied to a file whose first lines import the model's functions under
  fixed names, and numba caches it like any module.

Measured on the 2 shared cores this was written on, building a
:class:`Planner` takes 6.6 s for Tag and 4.8 s for RockSample from a cold
cache (what the other two ways pay in every process) and 0.02 to 0.2 s warm.
Since their small functions are inlined into the search (``inline="always"``,
which made their searches 1.3 to 2.8 times faster), 20 s for Tag and 6 s for
RockSample(7, 8) (against 6.9 s and 3.1 s just before, in the same session);
the driving search, whose model is not inlined, 10 s either way.
In all three numba calls the model's functions directly (it specialises on
the dispatcher), so compile time is what tells them apart.

The generated file sits in a cache folder (``LEADER_DESPOT_CACHE``, else the
package's ``__pycache__``, else the system's temporary folder) under a name
that holds a digest of its sources: the template, the model's modules and
every project module they import, transitively
(:func:`sim2d.kernel_cache.sources_digest`: :mod:`leader.despot.tree`, and for
the driving model the simulator's kernels). numba checks a cached function
against its own file only, so an edit to any kernel the search reaches must
change the file; the model's own kernels are kept fresh the same way by
:mod:`sim2d.kernel_cache`. The digest costs about 35 ms the first time in a
process (parsing eleven files for the driving model) and 0.1 ms after.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import glob
import hashlib
import importlib
import importlib.util
import os
import sys
import tempfile
import time
import types
from pathlib import Path

import numba
import numpy as np

from leader.despot import tree as tree_mod
from leader.despot.config import PlannerConfig
from leader.despot.model import Model
from sim2d import kernel_cache

_TEMPLATE = Path(__file__).with_name("_kernels.py")
_MARK = ("_model_step = _model_default_action = _model_upper_bound = _model_rollout = _model_rollout_group = None"
         "  # MODEL")
_MODEL_FUNCTIONS = (
    ("_model_step", "step"),
    ("_model_default_action", "default_action"),
    ("_model_upper_bound", "upper_bound"),
    ("_model_rollout", "rollout"),  # optional: without it the template's own loop
    ("_model_rollout_group", "rollout_group"),  # optional: without it one rollout per scenario
)
_compiled: dict[tuple, types.ModuleType] = {}

# Python-side batching: a kernel call aims at this much work [s], so the
# clock is read often enough to keep the budget while the call overhead (tens
# of microseconds) stays small; and no expansion starts that the cost estimate
# says would take more than this share of the time left.
_BATCH_SECONDS = 0.004
_SAFETY = 0.8


@dataclasses.dataclass(frozen=True)
class SearchResult:
    """What one search found, and what it cost."""

    action: int
    """The root action with the best lower bound."""
    value: float
    """V-hat: that action's lower bound, an expected discounted return."""
    lower: float
    """Root lower bound."""
    upper: float
    """Root upper bound."""
    action_lower: np.ndarray
    """(num_actions,) lower bound per root action."""
    action_upper: np.ndarray
    """(num_actions,) upper bound per root action."""
    trials: int
    """Trials run (summed over the trees of independent searches, ``PlannerConfig.searches``)."""
    nodes: int
    """Belief nodes in the tree (summed, as ``trials``)."""
    expansions: int
    """Belief nodes expanded (each adds num_actions action nodes; summed, as ``trials``)."""
    max_depth: int
    """Deepest node a trial reached."""
    time_s: float
    """Wall-clock time of the search [s], random tables and root included."""
    stop: str
    """Why it stopped: "trials", "time", "gap" (root gap under target) or "full"."""
    kernel_s: float = 0.0
    """Wall-clock time inside the trial kernels [s]; the rest of ``time_s`` is
    the root's set-up (its rollouts) and the per-move Python around them
    (summed over independent searches, so it may exceed ``time_s``)."""
    stops: tuple = ()
    """Why each of the independent searches stopped (``stop`` of each, in order)."""


class Planner:
    """An IS-DESPOT planner for one model and one configuration.

    Construction compiles the search for the model (or loads it from numba's
    cache), so that the first search is timed like every other.
    """

    def __init__(self, model: Model, config: PlannerConfig) -> None:
        if model.discount is not None and not np.isclose(model.discount, config.discount):
            raise ValueError(
                f"model {model.name!r} has bounds for discount {model.discount}, "
                f"the planner uses {config.discount}"
            )
        self.model = model
        self.config = config
        self.kernels = compile_model(model)
        max_rows = int(config.state_memory_mb * 2**20 // (8 * model.state_dim))
        roll_rows = 0
        if model.rollout_reuse is not None and config.rollout_depth > 0:
            roll_rows = tree_mod.Tree.roll_rows_in(config.rollout_memory_mb, model.state_dim, config.rollout_depth,
                                                   model.num_actions)
        self.trees = [tree_mod.Tree(config.belief_capacity, model.num_actions, config.num_scenarios,
                                    model.state_dim, max_rows, roll_rows, config.rollout_depth)
                      for _ in range(config.searches)]
        self.tree = self.trees[0]
        self._pool = None
        self._compile_signatures(model.data)

    def search(
        self,
        states: np.ndarray,
        weights: np.ndarray,
        rng: np.random.Generator,
        data: tuple | None = None,
    ) -> SearchResult:
        """Plan from K scenarios' start states.

        Args:
            states: (K, state_dim) float64 start states, sampled from the
                proposal q (from the belief p itself for plain DESPOT); with
                ``config.searches`` S > 1 also (S, K, state_dim), each search
                its own K (a 2-D array: every search the same).
            weights: (K,) importance weights p/q, non-negative, summing to one;
                (S, K) beside (S, K, state_dim) states.
            rng: the generator the random tables are drawn from (search 0's
                first, then search 1's, ...).
            data: the model's data for this search (see
                :mod:`leader.despot.model`); default ``model.data``. Searches
                after the first work on copies of it.

        Returns:
            The chosen action, its value and the search's statistics; with
            S > 1 searches the action of highest mean lower bound over their
            trees, and their trials, nodes and expansions summed.
        """
        t_start = time.perf_counter()
        cfg = self.config
        model = self.model
        data = model.data if data is None else data
        num = cfg.searches
        states = np.ascontiguousarray(states, dtype=np.float64)
        weights = np.ascontiguousarray(weights, dtype=np.float64)
        if states.ndim == 3 and num > 1:
            if states.shape[0] != num:
                raise ValueError(f"states for {num} searches must be ({num}, K, {model.state_dim}), "
                                 f"got {states.shape}")
            per_search = list(zip(states, weights if weights.ndim == 2 else [weights] * num))
        else:
            per_search = [(states, weights)] * num
        for st, w in per_search:
            _check_start(st, w, model.state_dim)
        columns = cfg.depth + cfg.rollout_depth
        tables = []
        for st, _ in per_search:
            tables.append((rng.random((st.shape[0], columns)), rng.random((st.shape[0], columns))))
        deadline = None if cfg.time_per_move is None else t_start + cfg.time_per_move
        jobs = [(tree, st, w, rand, prand, data if s == 0 else _copy_data(data))
                for s, (tree, (st, w), (rand, prand)) in enumerate(zip(self.trees, per_search, tables))]
        if num == 1:
            outcomes = [self._run(*jobs[0], deadline)]
        else:
            if self._pool is None:
                self._pool = concurrent.futures.ThreadPoolExecutor(num - 1, thread_name_prefix="despot")
            futures = [self._pool.submit(self._run, *job, deadline) for job in jobs[1:]]
            outcomes = [self._run(*jobs[0], deadline)] + [f.result() for f in futures]
        elapsed = time.perf_counter() - t_start
        answers = [self._answer(tree, st, w, prand, d, elapsed, stop, kernel_s)
                   for (tree, st, w, _, prand, d), (stop, kernel_s) in zip(jobs, outcomes)]
        return answers[0] if num == 1 else _combine(answers, elapsed)

    def _run(self, tree, states, weights, rand, prand, data, deadline) -> tuple[str, float]:
        """Trials on one tree until its budget is spent: (why it stopped, seconds in the kernels)."""
        cfg = self.config
        model = self.model
        tree.reserve_scenarios(states.shape[0])
        k = self.kernels
        discount, xi, lam = float(cfg.discount), float(cfg.xi), float(cfg.regularization)
        roll = tree.roll
        reuse = self.reuses_rollouts(data)
        k._init_root(tree.b_int, tree.b_float, tree.scen, tree.src, tree.counts, states,
                     weights, rand, prand, data, discount, lam, cfg.rollout_depth, roll, reuse)

        unlimited = np.iinfo(np.int64).max
        max_work, hard_work = (unlimited, unlimited) if deadline is None else (1, unlimited)
        unit_cost = None  # seconds per scenario expanded
        kernel_s = 0.0
        resume = -1
        stop = ""
        while not stop:
            trials_left = unlimited
            if cfg.max_trials is not None:
                trials_left = cfg.max_trials - int(tree.counts[tree_mod.C_TRIALS])
            t_call = time.perf_counter()
            status, _, resume, work = k._run_trials(
                tree.b_int, tree.b_float, tree.q_int, tree.q_float, tree.scen, tree.src,
                tree.states, tree.counts, states, weights, rand, prand, data, model.num_actions,
                cfg.depth, cfg.rollout_depth, discount, xi, lam, float(cfg.target_gap), trials_left,
                max_work, hard_work, resume, roll, reuse)
            now = time.perf_counter()
            kernel_s += now - t_call
            if status == k.STATUS_ROOM:
                if not tree.reserve(cfg.max_belief_nodes):
                    stop = "full"
                roll = tree.roll
            elif status == k.STATUS_GAP:
                stop = "gap"
            elif status == k.STATUS_BUDGET:
                stop = "trials"
            if stop or deadline is None:
                continue
            if work > 0:
                per_unit = (now - t_call) / work
                unit_cost = per_unit if unit_cost is None else 0.5 * (unit_cost + per_unit)
            remaining = deadline - now
            if remaining <= 0.0 or (status == k.STATUS_WORK and work == 0):
                stop = "time"  # out of time, or the next expansion would not fit
            elif unit_cost is not None:
                hard_work = max(1, int(_SAFETY * remaining / unit_cost))
                max_work = max(1, int(min(_BATCH_SECONDS, remaining) / unit_cost))
        if resume >= 0:  # an interrupted trial: keep what it expanded
            tree_mod._backup(tree.b_int, tree.b_float, tree.q_int, tree.q_float, resume,
                             model.num_actions, lam)
        return stop, kernel_s

    def reuses_rollouts(self, data) -> bool:
        """Whether searches on ``data`` carry the parents' rollouts on to their children
        (:attr:`leader.despot.model.Model.rollout_reuse`, ``PlannerConfig.rollout_memory_mb``)."""
        reuse = self.model.rollout_reuse
        return reuse is not None and self.tree.roll_state.shape[0] > 0 and bool(reuse(data))

    def _answer(self, tree, states, weights, prand, data, elapsed, stop, kernel_s) -> SearchResult:
        num_actions = self.model.num_actions
        first = int(tree.b_int[0, tree_mod.B_FIRST_CHILD])
        root = tree.b_float[0]
        if first >= 0:
            q = tree.q_float[first:first + num_actions]
            action_lower = q[:, tree_mod.Q_LOWER].copy()
            action_upper = q[:, tree_mod.Q_UPPER].copy()
            action = int(np.argmax(action_lower))
            value = float(action_lower[action])
        else:  # the root never got room to expand: fall back on the default policy
            best = int(np.argmax(weights))
            action = int(self.model.default_action(states[best], 0, prand[best, 0], data))
            action_lower = np.full(num_actions, -np.inf)
            action_upper = np.full(num_actions, np.inf)
            value = float(root[tree_mod.B_LOWER])
        c = tree.counts
        return SearchResult(
            action=action,
            value=value,
            lower=float(root[tree_mod.B_LOWER]),
            upper=float(root[tree_mod.B_UPPER]),
            action_lower=action_lower,
            action_upper=action_upper,
            trials=int(c[tree_mod.C_TRIALS]),
            nodes=int(c[tree_mod.C_BELIEF]),
            expansions=int(c[tree_mod.C_EXPANSIONS]),
            max_depth=int(c[tree_mod.C_MAX_DEPTH]),
            time_s=elapsed,
            stop=stop,
            kernel_s=kernel_s,
            stops=(stop,),
        )

    def _compile_signatures(self, data: tuple) -> None:
        """Compile (or load from cache) the kernels for this model's argument types."""
        tree = self.tree
        states = np.zeros((1, self.model.state_dim))
        vec = np.zeros(1)
        table = np.zeros((1, 1))
        k = self.kernels
        _compile(k._init_root, tree.b_int, tree.b_float, tree.scen, tree.src, tree.counts,
                 states, vec, table, table, data, 0.0, 0.0, 0, tree.roll, False)
        _compile(k._run_trials, tree.b_int, tree.b_float, tree.q_int, tree.q_float, tree.scen,
                 tree.src, tree.states, tree.counts, states, vec, table, table, data, 0, 0, 0, 0.0,
                 0.0, 0.0, 0.0, 0, 0, 0, 0, tree.roll, False)
        _compile(tree_mod._backup, tree.b_int, tree.b_float, tree.q_int, tree.q_float, 0, 0, 0.0)


def _check_start(states: np.ndarray, weights: np.ndarray, state_dim: int) -> None:
    if states.ndim != 2 or states.shape[1] != state_dim or states.shape[0] < 1:
        raise ValueError(f"states must be (K, {state_dim}) with K >= 1, got {states.shape}")
    if weights.shape != (states.shape[0],):
        raise ValueError(f"weights must be ({states.shape[0]},), got {weights.shape}")
    if not np.all(np.isfinite(weights)) or np.any(weights < 0.0):
        raise ValueError("weights must be finite and non-negative")
    if abs(weights.sum() - 1.0) > 1e-6:
        raise ValueError(f"weights must sum to one, they sum to {weights.sum()}")


def _copy_data(data):
    """A copy of a model's data whose arrays (scratch buffers among them) are its own.

    Each array keeps its dtype, layout and writeability, so that the search's
    compiled signature still fits.
    """
    if isinstance(data, np.ndarray):
        out = data.copy()
        out.flags.writeable = data.flags.writeable
        return out
    if isinstance(data, tuple):
        items = [_copy_data(v) for v in data]
        return type(data)(*items) if hasattr(data, "_fields") else tuple(items)
    return data


def _combine(answers: list[SearchResult], elapsed: float) -> SearchResult:
    """One answer from independent searches: their root bounds averaged, their work summed.

    A search whose root never expanded has no action bounds; it is left out of
    the average (all of them without bounds: the first one's fallback).
    """
    rooted = [a for a in answers if np.all(np.isfinite(a.action_lower))]
    if rooted:
        action_lower = np.mean([a.action_lower for a in rooted], axis=0)
        action_upper = np.mean([a.action_upper for a in rooted], axis=0)
        action = int(np.argmax(action_lower))
        value = float(action_lower[action])
    else:
        first = answers[0]
        action_lower, action_upper, action, value = first.action_lower, first.action_upper, first.action, first.value
    return SearchResult(
        action=action,
        value=value,
        lower=float(np.mean([a.lower for a in answers])),
        upper=float(np.mean([a.upper for a in answers])),
        action_lower=action_lower,
        action_upper=action_upper,
        trials=sum(a.trials for a in answers),
        nodes=sum(a.nodes for a in answers),
        expansions=sum(a.expansions for a in answers),
        max_depth=max(a.max_depth for a in answers),
        time_s=elapsed,
        stop=answers[0].stop,
        kernel_s=sum(a.kernel_s for a in answers),
        stops=tuple(a.stop for a in answers),
    )


def _compile(dispatcher, *args) -> None:
    dispatcher.compile(tuple(numba.typeof(a) for a in args))


def compile_model(model: Model) -> types.ModuleType:
    """The search kernels compiled against ``model``'s functions (a module).

    One module per set of model functions and process; numba caches its
    machine code on disk across processes.
    """
    key = tuple(getattr(model, field) for _, field in _MODEL_FUNCTIONS)
    module = _compiled.get(key)
    if module is None:
        source, name = _generated_source(model)
        path = _cache_dir() / f"{name}.py"
        if not path.exists() or path.read_text() != source:
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(source)
            os.replace(tmp, path)
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        _compiled[key] = module
    return module


def is_cached(model: Model) -> bool:
    """Whether the search compiled against ``model``'s functions is in numba's disk cache already.

    True where its generated module (named after the digest of today's
    sources) exists and numba has written an index of cached machine code
    beside it; False on a fresh checkout and after an edit to any file the
    search or the model imports (each of which costs a compile of the kernels).
    Reads files only: compiles nothing.
    """
    _, name = _generated_source(model)
    folder = _cache_dir()
    return (folder / f"{name}.py").is_file() and any((folder / "__pycache__").glob(f"{glob.escape(name)}.*.nbi"))


def _generated_source(model: Model, root: Path | None = None) -> tuple[str, str]:
    """The generated module's source and name for ``model``.

    Args:
        root: the project folder whose sources are hashed, holding the same
            files as this checkout (a copy, in tests); default this checkout.
    """
    template = _TEMPLATE.read_text()
    if template.count(_MARK) != 1:
        raise RuntimeError(f"{_TEMPLATE} lost its model marker line")
    imports = []
    files = [_TEMPLATE]
    for alias, field in _MODEL_FUNCTIONS:
        fn = getattr(model, field)
        if fn is None:
            imports.append(f"{alias} = None")
            continue
        module_name = fn.py_func.__module__
        fn_name = fn.py_func.__name__
        module = importlib.import_module(module_name)
        if getattr(module, fn_name, None) is not fn:
            raise TypeError(
                f"model {model.name!r}: {field} must be reachable as {module_name}.{fn_name}"
            )
        imports.append(f"from {module_name} import {fn_name} as {alias}")
        files.append(Path(module.__file__))
    if root is None:
        sources = kernel_cache.sources_digest(files)
    else:
        sources = kernel_cache.sources_digest(
            [Path(root) / Path(f).resolve().relative_to(kernel_cache.ROOT) for f in files], root)
    digest = hashlib.sha256("\0".join([sources, *imports]).encode()).hexdigest()[:16]
    # Named after the model's module, not the model: models that share
    # functions (RockSample of every size) share the compiled search.
    stem = model.step.py_func.__module__.rsplit(".", 1)[-1]
    stem = "".join(ch if ch.isalnum() else "_" for ch in stem)
    header = "\n".join(imports) + f"  # generated from {stem}, sources {digest}"
    return template.replace(_MARK, header), f"despot_search_{stem}_{digest}"


def _cache_dir() -> Path:
    candidates = []
    if os.environ.get("LEADER_DESPOT_CACHE"):
        candidates.append(Path(os.environ["LEADER_DESPOT_CACHE"]))
    candidates.append(Path(__file__).parent / "__pycache__" / "generated")
    user = getattr(os, "getuid", lambda: "user")()
    candidates.append(Path(tempfile.gettempdir()) / f"leader-despot-{user}")
    for folder in candidates:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            probe = folder / f".probe{os.getpid()}"
            probe.write_text("")
            probe.unlink()
            return folder
        except OSError:
            continue
    raise RuntimeError(f"no writable folder for generated search modules among {candidates}")
