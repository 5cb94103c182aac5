"""LEADER: learned attention over driving behaviours for planning under uncertainty.

The planner, the driving POMDP, attention and learning. Depends on :mod:`sim2d`,
never the other way round.
"""

from sim2d import kernel_cache as _kernel_cache

__version__ = "0.1.0"

# Before any of leader's kernels is decorated: their numba cache follows the files they reach.
_kernel_cache.install()
