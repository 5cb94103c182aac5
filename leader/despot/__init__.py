"""IS-DESPOT: an anytime online POMDP planner in numba.

DESPOT (Somani et al. 2013; Ye et al., JAIR 2017) with importance sampling
(Luo et al., IJRR 2019), compiled against any model written as numba
functions over state rows.

Modules:

- :mod:`~leader.despot.config`: :class:`PlannerConfig` and its presets
  (``DESPOT_BENCHMARK``; the driving planner's is
  ``leader.driving.planner.LEADER_PLANNER``).
- :mod:`~leader.despot.model`: :class:`Model`, the interface a problem
  implements (``step``, ``default_action``, ``upper_bound``, its data).
- :mod:`~leader.despot.search`: :class:`Planner` and :class:`SearchResult`;
  how the search is compiled per model.
- :mod:`~leader.despot.tree`: the tree's preallocated tables and the kernels
  that back up, select and prune one node.
- :mod:`~leader.despot._kernels`: the template of the per-model kernels
  (root, expansion, rollouts, trials).
- :mod:`~leader.despot.importance`: proposals and weights p/q, with the common
  case of independent discrete hidden variables.
- :mod:`~leader.despot.belief`: the belief protocol and a model-agnostic
  particle belief.
- :mod:`~leader.despot.episode`, :mod:`~leader.despot.benchmark`: episodes
  and the ``leader bench despot`` benchmark.
- :mod:`~leader.despot.problems`: Tiger, Tag and RockSample(n, k).

A search in four lines::

    planner = Planner(model, PlannerConfig(num_scenarios=500, time_per_move=1.0))
    states, weights = belief.sample(500, rng, proposal)   # (K, state_dim), (K,)
    result = planner.search(states, weights, rng)          # data=... per step if it changes
    result.action, result.value, result.trials, result.time_s

Writing a model: see :mod:`leader.despot.model` for the three functions'
contracts, and :mod:`leader.despot.problems.rocksample` for a short example.
"""
