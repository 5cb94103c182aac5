"""Scene files: a map, its traffic side, the ego's reference routes and crowd settings.

A scene is a TOML file beside its network::

    name = "magic"
    network = "magic.net.xml"      # relative to this file
    osm = "magic.osm"              # the source it was imported from (optional)
    traffic = "left"               # "left" or "right"

    [crowd]                        # crowd settings (see sim2d's crowd config)
    num_cars = 75

    [[routes]]
    name = "train-0"
    split = "train"                # "train" or "test"
    start = [12.5, -3.0]           # [m], map coordinates
    goal = [180.0, 44.0]
    start_heading = 1.57           # [rad], optional: picks the carriageway
    seed = 0                       # crowd set-up of this route
    [routes.crowd]                 # optional per-route overrides of [crowd]
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from types import MappingProxyType
from typing import Mapping

from sim2d.errors import MapError
from sim2d.lane_graph import LaneGraph, LanePath, load_lane_graph

SPLITS = ("train", "test")


@dataclass(frozen=True)
class Route:
    """One ego reference route with its crowd set-up.

    Attributes:
        name: unique within the scene.
        split: ``train`` or ``test`` (held out).
        start: (2,) start point [m].
        goal: (2,) goal point [m].
        start_heading: direction of travel at the start [rad], or None.
        seed: seed of this route's crowd set-up.
        crowd: overrides of the scene's crowd settings for this route.
    """

    name: str
    split: str
    start: tuple[float, float]
    goal: tuple[float, float]
    start_heading: float | None = None
    seed: int = 0
    crowd: Mapping[str, object] = field(default_factory=lambda: MappingProxyType({}))


@dataclass(frozen=True, eq=False)
class Scene:
    """A map with its routes and crowd settings, as read from a scene file.

    Attributes:
        name: the map's name.
        path: the scene file.
        network: the SUMO network file.
        lefthand: True for left-hand traffic.
        routes: the ego routes, in file order.
        crowd: the scene's crowd settings (read-only mapping).
    """

    name: str
    path: Path
    network: Path
    lefthand: bool
    routes: tuple[Route, ...]
    crowd: Mapping[str, object]

    def routes_for(self, split: str) -> tuple[Route, ...]:
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, not {split!r}")
        return tuple(r for r in self.routes if r.split == split)

    def route(self, key: int | str, split: str | None = None) -> Route:
        """A route by name, or by position (within ``split`` if given)."""
        pool = self.routes if split is None else self.routes_for(split)
        if isinstance(key, str):
            for r in pool:
                if r.name == key:
                    return r
            raise MapError(self.path, f"no route named {key!r}")
        if not 0 <= key < len(pool):
            raise MapError(self.path, f"route {key} out of range (there are {len(pool)})")
        return pool[key]

    def crowd_for(self, route: Route) -> dict:
        """The scene's crowd settings with the route's overrides applied."""
        return {**self.crowd, **route.crowd}

    def lane_graph(self) -> LaneGraph:
        """The scene's lane graph (loaded once per scene object)."""
        return self._graph

    @cached_property
    def _graph(self) -> LaneGraph:
        g = load_lane_graph(self.network)
        if g.lefthand != self.lefthand:
            side = "left" if g.lefthand else "right"
            raise MapError(self.path, f"traffic = {'left' if self.lefthand else 'right'!r} contradicts "
                           f"the network {self.network.name}, which is {side}-hand")
        return g

    def route_path(self, route: Route) -> LanePath:
        """The ego's reference path for ``route``: the shortest drive start -> goal."""
        return self.lane_graph().route(route.start, route.goal, start_heading=route.start_heading)


def _point(value, what: str, path: Path) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in value)
    except (TypeError, ValueError):
        raise MapError(path, f"{what} must be two numbers [x, y], not {value!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise MapError(path, f"{what} must be finite, not {value!r}")
    return x, y


def load_scene(path: str | os.PathLike) -> Scene:
    """Read and check a scene file.

    Raises:
        MapError: missing file, bad TOML, a missing or malformed field, a
            traffic side that contradicts the network, or duplicate route names.
    """
    path = Path(path)
    if not path.is_file():
        raise MapError(path, "no such file")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise MapError(path, f"not valid TOML: {exc}") from None
    for key in ("name", "network", "traffic"):
        if key not in data:
            raise MapError(path, f"missing field {key!r}")
    traffic = data["traffic"]
    if traffic not in ("left", "right"):
        raise MapError(path, f"traffic must be 'left' or 'right', not {traffic!r}")
    network = (path.parent / data["network"]).resolve()
    if not network.is_file():
        raise MapError(path, f"network file {data['network']!r} not found beside the scene")
    crowd = data.get("crowd", {})
    if not isinstance(crowd, dict):
        raise MapError(path, "[crowd] must be a table")
    routes = []
    names = set()
    for k, r in enumerate(data.get("routes", [])):
        name = r.get("name", f"route-{k}")
        if name in names:
            raise MapError(path, f"duplicate route name {name!r}")
        names.add(name)
        split = r.get("split", "train")
        if split not in SPLITS:
            raise MapError(path, f"route {name!r}: split must be 'train' or 'test', not {split!r}")
        if "start" not in r or "goal" not in r:
            raise MapError(path, f"route {name!r} needs start and goal")
        heading = r.get("start_heading")
        if heading is not None and not isinstance(heading, (int, float)):
            raise MapError(path, f"route {name!r}: start_heading must be a number [rad]")
        overrides = r.get("crowd", {})
        if not isinstance(overrides, dict):
            raise MapError(path, f"route {name!r}: crowd overrides must be a table")
        routes.append(Route(
            name=name, split=split,
            start=_point(r["start"], f"route {name!r} start", path),
            goal=_point(r["goal"], f"route {name!r} goal", path),
            start_heading=None if heading is None else float(heading),
            seed=int(r.get("seed", k)),
            crowd=MappingProxyType(dict(overrides)),
        ))
    return Scene(name=str(data["name"]), path=path, network=network, lefthand=traffic == "left",
                 routes=tuple(routes), crowd=MappingProxyType(dict(crowd)))


# Where the project's scenes live: a wheel carries ``maps/`` as the data folder
# ``sim2d/maps`` (pyproject.toml says why); a checkout has it at the top, beside
# the packages. The installed folder is looked for first, so that an installed
# copy never reads some other distribution's top-level ``maps``.
_INSTALLED_MAPS = Path(__file__).resolve().parent / "maps"
_CHECKOUT_MAPS = Path(__file__).resolve().parent.parent / "maps"


def scene_dir() -> Path:
    """The project's own ``maps/`` folder: inside the installed package, or at the top of a checkout."""
    return _INSTALLED_MAPS if _INSTALLED_MAPS.is_dir() else _CHECKOUT_MAPS


def project_scene_names() -> list[str]:
    """Names of the project's own scenes (``maps/NAME.toml``), sorted."""
    return sorted(p.stem for p in scene_dir().glob("*.toml"))


def project_scene(name: str) -> Scene:
    """One of the project's own scenes by name (``magic``, ``meskel``, ``highway``, ...)."""
    path = scene_dir() / f"{name}.toml"
    if not path.is_file():
        raise MapError(path, f"no scene named {name!r}; known: {', '.join(project_scene_names()) or 'none'}")
    return load_scene(path)


def resolve_scene(name_or_path: str | os.PathLike) -> Scene:
    """A scene from a command line or a config: a scene file path, or a project scene's name.

    A value ending in ``.toml``, or naming an existing file, is read as a scene
    file; anything else is the name of one of the project's scenes.

    Raises:
        MapError: a file that is missing or malformed, or an unknown name (the
            error lists the known names).
    """
    text = os.fspath(name_or_path)
    if is_scene_path(text):
        return load_scene(text)
    return project_scene(text)


def is_scene_path(name_or_path: str | os.PathLike) -> bool:
    """Whether :func:`resolve_scene` reads ``name_or_path`` as a scene file (not a project scene's name)."""
    text = os.fspath(name_or_path)
    return text.endswith(".toml") or Path(text).is_file()
