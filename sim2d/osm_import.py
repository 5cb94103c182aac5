"""OpenStreetMap -> SUMO network, with SUMO's ``netconvert``.

OSM ways carry roads, not lanes; netconvert derives lanes, junction connector
lanes and turn rules (roundabouts, lane drops, left-hand traffic included),
as the SUMMIT simulator does for the paper's maps. Traffic side is not
detected from the data: the caller says which it is.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

from sim2d.errors import MapError

# OSM highway values that carry cars; other ways (footways, rail, ...) are dropped.
DRIVABLE_HIGHWAYS = frozenset({
    "motorway", "motorway_link", "trunk", "trunk_link", "primary", "primary_link",
    "secondary", "secondary_link", "tertiary", "tertiary_link", "unclassified",
    "residential", "living_street", "service", "road",
})

# Options that give correct lane topology for driving. Not used, on purpose:
# --remove-edges.isolated, which can delete both carriageways of a clipped extract.
NETCONVERT_OPTIONS = (
    "--osm.turn-lanes", "true",          # turn:lanes tags -> per-lane connections
    "--ramps.guess", "true",             # on/off ramps get their acceleration lanes
    "--junctions.join", "true",          # clusters of OSM nodes -> one junction
    "--geometry.remove", "true",         # merge chains of edges without junctions
    "--tls.discard-simple", "true",      # no traffic lights where there is no conflict
    "--keep-edges.by-vclass", "passenger",
    "--no-turnarounds", "true",          # no U-turn connector lanes
    "--junctions.corner-detail", "5",    # smooth junction lanes
    "--output.original-names", "true",
    "--no-warnings", "true",
)


def find_netconvert() -> str:
    """Path of a ``netconvert`` executable.

    Looks on PATH, then in the ``eclipse-sumo`` package (the ``osm`` extra).

    Raises:
        MapError: when neither has one.
    """
    exe = shutil.which("netconvert")
    if exe:
        return exe
    try:
        import sumo  # the eclipse-sumo wheel

        cand = Path(sumo.SUMO_HOME) / "bin" / "netconvert"
        if cand.exists():
            return str(cand)
    except ImportError:
        pass
    raise MapError("netconvert", "not found: install the 'osm' extra (pip install 'leader-py[osm]') "
                   "or put SUMO's netconvert on PATH")


def check_osm(osm_path: str | os.PathLike) -> int:
    """Check that an OSM XML file parses and has drivable ways.

    Returns:
        The number of drivable ways.

    Raises:
        MapError: missing file, malformed XML, not OSM, or no drivable way.
    """
    path = Path(osm_path)
    if not path.is_file():
        raise MapError(path, "no such file")
    num_drivable = 0
    root_tag = None
    try:
        for event, elem in ET.iterparse(path, events=("start", "end")):
            if event == "start":
                if root_tag is None:
                    root_tag = elem.tag
                continue
            if elem.tag == "way":
                for tag in elem.iter("tag"):
                    if tag.get("k") == "highway" and tag.get("v") in DRIVABLE_HIGHWAYS:
                        num_drivable += 1
                        break
                elem.clear()
    except ET.ParseError as exc:
        raise MapError(path, f"malformed XML: {exc}") from None
    if root_tag != "osm":
        raise MapError(path, f"not an OpenStreetMap file (root element <{root_tag}>, expected <osm>)")
    if num_drivable == 0:
        raise MapError(path, "no drivable ways (no way with a highway=* tag for cars)")
    return num_drivable


def import_osm(osm_path: str | os.PathLike, out_path: str | os.PathLike, *, lefthand: bool,
               netconvert: str | None = None, timeout_s: float = 300.0) -> Path:
    """Convert an OSM extract into a SUMO ``.net.xml`` with lanes and junction lanes.

    The output appears atomically: it is written to a temporary file beside
    ``out_path`` and renamed only when netconvert succeeded, so a failure never
    leaves a half-written network.

    Args:
        osm_path: the OSM XML file.
        out_path: the ``.net.xml`` to write.
        lefthand: True for left-hand traffic (UK, Singapore, India, ...).
        netconvert: the executable; found with :func:`find_netconvert` if None.
        timeout_s: give up after this long [s].

    Returns:
        ``out_path`` as a Path.

    Raises:
        MapError: bad input, netconvert missing, or netconvert failed (its own
            message is included).
    """
    osm_path, out_path = Path(osm_path), Path(out_path)
    check_osm(osm_path)
    exe = netconvert or find_netconvert()
    out_path.parent.mkdir(parents=True, exist_ok=True)
    # netconvert records its input and output names in the file's header: run
    # it beside the input and write into a private folder under the final name,
    # so that the header names files relative to it and the rename is atomic.
    tmp_dir = os.path.abspath(tempfile.mkdtemp(prefix=f".{out_path.name}.", dir=out_path.parent))
    tmp_out = os.path.join(tmp_dir, out_path.name)
    cmd = [exe, "--osm-files", os.path.relpath(osm_path.resolve(), tmp_dir),
           "--output-file", out_path.name, *NETCONVERT_OPTIONS]
    if lefthand:
        cmd += ["--lefthand", "true"]
    try:
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s,
                                  cwd=tmp_dir)
        except (FileNotFoundError, PermissionError) as exc:
            raise MapError(exe, f"netconvert could not be started: {exc}") from None
        except subprocess.TimeoutExpired:
            raise MapError(osm_path, f"netconvert did not finish within {timeout_s:g} s") from None
        if proc.returncode != 0:
            msg = (proc.stderr or proc.stdout).strip() or f"exit status {proc.returncode}"
            raise MapError(osm_path, f"netconvert failed: {msg}")
        if not os.path.exists(tmp_out) or os.path.getsize(tmp_out) == 0:
            raise MapError(osm_path, "netconvert wrote no network")
        os.replace(tmp_out, out_path)
    finally:
        shutil.rmtree(tmp_dir, ignore_errors=True)
    return out_path
