"""sim2d: a light, deterministic 2D traffic simulator on OSM-derived lane graphs.

Modules: ``lane_graph``, ``polyline``, ``scene`` (maps); ``paths``, ``kinematics``,
``collision``, ``spatial``, ``gamma``, ``intentions`` (numba kernels); ``crowd``,
``world``, ``observe`` (the simulation). The names below are the common entry points.
"""

from sim2d.crowd import PAPER_CROWD, CrowdConfig
from sim2d.observe import Observation
from sim2d.world import ExoState, Simulator, SimConfig, Streams, World, WorldState, make_streams

# The observation function stays sim2d.observe.observe: exporting it here would hide the module.
__all__ = ["PAPER_CROWD", "CrowdConfig", "ExoState", "Observation", "SimConfig", "Simulator", "Streams", "World",
           "WorldState", "make_streams"]
