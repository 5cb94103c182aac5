"""The paper's evaluation (section 6): held-out runs, the results tables and the learning curves.

- :mod:`leader.evaluation.protocol`: the jobs of a protocol (planner x run,
  spread evenly over the held-out routes, seeded by run index), running them
  on worker processes or Ray, and the resumable ``runs.jsonl`` log;
- :mod:`leader.evaluation.tables`: the paper's table in Markdown and CSV,
  mean +- two standard deviations of the mean, per map and overall;
- :mod:`leader.evaluation.curves`: the learning curves of a training run
  (figure 3) from its CSV / JSONL log or TensorBoard events;
- :mod:`leader.evaluation.summit`: scenes on the real OpenStreetMap extracts
  (the generalisation set);
- :mod:`leader.evaluation.truth`: the agents' true intentions, the one
  evaluation-only way to them (no planner may read them);
- :mod:`leader.evaluation.belief_check`: the intention belief scored against
  the truth (log-loss, Brier, reliability).
"""
