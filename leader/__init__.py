"""LEADER: learned attention over driving behaviours for planning under uncertainty.

The planner, the driving POMDP, attention and learning. Depends on :mod:`sim2d`,
never the other way round.
"""

__version__ = "0.1.0"
