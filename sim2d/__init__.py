"""sim2d: a light, deterministic 2D traffic simulator on OSM-derived lane graphs.

Modules: ``lane_graph``, ``polyline``, ``scene`` (maps); ``paths``, ``kinematics``,
``collision``, ``spatial``, ``gamma``, ``intentions``, ``motion`` (numba kernels);
``crowd``, ``world``, ``observe`` (the simulation). The names below are the common
entry points; they load on first use, so map code does not pay for numba.
``kernel_cache`` makes numba's cache of every project kernel follow the files it
reaches (installed here, before any kernel is compiled).
"""

import importlib

from sim2d import kernel_cache as _kernel_cache

_kernel_cache.install()

_EXPORTS = {
    "PAPER_CROWD": "sim2d.crowd", "CrowdConfig": "sim2d.crowd", "Observation": "sim2d.observe",
    "ExoState": "sim2d.world", "Simulator": "sim2d.world", "SimConfig": "sim2d.world", "Streams": "sim2d.world",
    "World": "sim2d.world", "WorldState": "sim2d.world", "make_streams": "sim2d.world",
}
# The observation function stays sim2d.observe.observe: exporting it here would hide the module.
__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'sim2d' has no attribute {name!r}")
