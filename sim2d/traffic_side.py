"""Which side of the road an OpenStreetMap export drives on, from where it lies.

OSM data rarely says the traffic side: a ``driving_side=left|right`` tag is
set on a few countries' boundary relations and on odd ways, and an export of a
small box seldom holds either. Its ``<bounds>`` element (or, without one, its
nodes' latitude and longitude) does say where it is, and that is enough here:
:func:`expected_side` reads both, and :data:`REGIONS` is a small table of the
world in latitude/longitude boxes.

The left-hand-traffic countries and territories are those of the list in
Wikipedia's "Left- and right-hand traffic" article (section "Current
practice", as of 2024), which is the list commonly cited: in Europe the United
Kingdom, Ireland, the Isle of Man, the Channel Islands, Malta and Cyprus; in
Asia India, Pakistan, Bangladesh, Sri Lanka, Nepal, Bhutan, the Maldives,
Japan, Singapore, Malaysia, Indonesia, Brunei, East Timor, Thailand, Hong Kong
and Macau; in Oceania Australia, New Zealand, Papua New Guinea, the Solomon
Islands, Fiji, Samoa, Tonga, Kiribati, Tuvalu, Nauru, the Cook Islands, Niue,
Tokelau and Pitcairn; in Africa South Africa, Lesotho, Eswatini, Namibia,
Botswana, Zimbabwe, Mozambique, Zambia, Malawi, Tanzania, Kenya, Uganda,
Mauritius, the Seychelles, Saint Helena, Ascension and Tristan da Cunha; in
the Americas Jamaica, Trinidad and Tobago, Barbados, the Bahamas, Guyana,
Suriname, the Falkland Islands, Bermuda and the smaller Caribbean islands
(Antigua and Barbuda, Dominica, Grenada, Saint Kitts and Nevis, Saint Lucia,
Saint Vincent and the Grenadines, Anguilla, Montserrat, the British and US
Virgin Islands, the Cayman Islands, Turks and Caicos); in the Indian Ocean
also the British Indian Ocean Territory and Australia's Christmas and Cocos
Islands. Everywhere else drives on the right.

The boxes are approximate: they were drawn by hand to a few hundredths of a
degree at the borders that matter (Hong Kong and Shenzhen, Macau and Zhuhai,
Thailand and its neighbours along the Mekong, India and Myanmar or Tibet,
Zambia and the Congo) and far more coarsely at sea and inside a country. Near
a land border between the two sides (within some 10-30 km) a box can be on the
wrong side of it, so the answer comes with its reason and the import goes
ahead whatever it says. Where two left-hand neighbours' boxes overlap, the one
listed first names the place, so a town near such a border may be named after
its neighbour; the side is right either way.

Right-hand traffic is not a default: the right-hand world has boxes of its
own, coarse ones, listed after every left-hand box so that a left-hand place
inside them wins, plus a few right-hand places (the Congo Pedicle, Angola's
Cazombo bulge, the Philippines' islands off Borneo) listed before the
left-hand boxes that would otherwise take them. Three stretches of open sea
(the Indian Ocean, the South Atlantic, the South Pacific) answer "cannot
tell", and so does anywhere in no box at all (the Southern Ocean, the
Arctic); a box that touches them and land takes the land's side. Elsewhere
the coarse right-hand boxes also cover the sea, so an export that reaches far
out from a left-hand coast can touch one and get "cannot tell" (the left-hand
boxes take in some of their coastal waters: Malta's all of them).
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

Box = tuple[float, float, float, float]
"""(south, west, north, east) [degrees of latitude and longitude, WGS 84]."""


@dataclass(frozen=True)
class Region:
    """A place with one traffic side, as boxes.

    Attributes:
        name: as the warning names it ("India").
        lefthand: True for left-hand traffic, False for right-hand, None for
            open sea (the table cannot tell).
        boxes: the place's extent, several boxes where one would cover its
            neighbours.
    """

    name: str
    lefthand: bool | None
    boxes: tuple[Box, ...]


@dataclass(frozen=True)
class ExpectedSide:
    """The traffic side an export should have, and how that is known.

    Attributes:
        lefthand: True for left-hand traffic.
        reason: a clause that says how it is known, e.g. "the export's bounds
            lie in India (left-hand traffic)".
    """

    lefthand: bool
    reason: str

    @property
    def side(self) -> str:
        return "left" if self.lefthand else "right"


L, R = True, False
REGIONS: tuple[Region, ...] = (
    # Right-hand places that a left-hand box below would otherwise take: first.
    Region("the Democratic Republic of the Congo", R, (
        (-11.20, 24.60, -8.20, 28.40), (-12.00, 27.30, -11.20, 28.40), (-12.45, 27.95, -12.00, 28.40),
        (-12.80, 28.40, -11.95, 29.40))),
    Region("Angola", R, ((-13.00, 21.95, -10.80, 24.00),)),
    Region("the Philippines", R, ((6.00, 118.00, 6.30, 118.35), (4.50, 119.20, 5.00, 119.60))),
    # Europe
    Region("Guernsey or Jersey", L, ((49.15, -2.27, 49.28, -2.00), (49.40, -2.70, 49.75, -2.15))),
    Region("the Isle of Man", L, ((54.04, -4.83, 54.42, -4.30),)),
    Region("Ireland or Northern Ireland", L, ((51.40, -10.70, 55.45, -5.40),)),
    Region("the United Kingdom", L, (
        (49.85, -6.50, 51.50, -2.00), (50.50, -2.00, 51.50, 1.50), (51.50, -5.40, 55.50, 1.80),
        (55.25, -6.00, 55.50, -5.40), (55.50, -8.70, 60.90, -0.70))),
    Region("Malta", L, ((35.70, 14.05, 36.20, 14.75),)),  # with its coastal waters
    Region("Cyprus", L, ((34.55, 32.25, 35.71, 34.60),)),
    # South Asia
    Region("Sri Lanka", L, ((5.90, 79.50, 9.85, 81.90),)),
    Region("the Maldives", L, ((-0.70, 72.60, 7.10, 73.80),)),
    Region("the British Indian Ocean Territory", L, ((-7.50, 71.20, -5.20, 72.60),)),
    Region("Bhutan", L, ((26.70, 89.20, 28.25, 92.10), (26.70, 88.75, 27.30, 89.20))),
    Region("Nepal", L, (
        (28.50, 80.20, 29.90, 81.50), (27.80, 81.50, 29.40, 83.50), (27.00, 83.90, 28.20, 85.90),
        (26.40, 85.90, 27.90, 88.15))),
    Region("Bangladesh", L, (
        (21.60, 88.95, 22.95, 92.25), (22.95, 88.95, 24.10, 91.15), (24.10, 88.60, 25.15, 91.50),
        (24.50, 91.50, 25.15, 92.20), (25.15, 88.40, 26.00, 89.85), (20.70, 91.85, 21.60, 92.30),
        (21.60, 92.25, 23.70, 92.68))),
    Region("Pakistan", L, (
        (24.20, 63.30, 28.00, 68.80), (25.00, 61.80, 25.90, 63.30), (25.90, 62.50, 26.80, 63.30),
        (24.60, 68.80, 27.60, 69.90), (27.60, 66.50, 29.00, 70.50), (28.00, 63.50, 29.30, 66.80),
        (29.00, 66.80, 30.60, 72.50), (30.60, 69.50, 32.00, 74.40), (32.00, 70.50, 33.70, 73.90),
        (32.00, 73.90, 32.70, 74.55), (33.70, 71.30, 34.40, 73.60), (34.40, 71.70, 35.50, 73.60),
        (35.00, 72.50, 36.40, 75.50), (35.50, 71.70, 36.40, 72.50))),
    Region("India", L, (
        (8.00, 68.00, 24.00, 87.00), (21.50, 68.00, 26.50, 88.95), (26.50, 68.00, 28.50, 85.00),
        (26.50, 85.00, 27.30, 88.95), (27.30, 88.00, 28.10, 88.80), (28.50, 68.00, 30.30, 80.30),
        (30.30, 72.00, 31.00, 80.00), (31.00, 72.00, 32.50, 78.50), (32.50, 73.90, 34.70, 78.30),
        (34.70, 74.00, 35.20, 77.90), (24.30, 88.95, 26.50, 94.10), (25.00, 94.10, 26.50, 94.50),
        (22.30, 91.15, 24.30, 93.10),
        (26.50, 88.95, 27.00, 95.20), (27.00, 88.95, 27.70, 96.00), (27.70, 92.70, 28.20, 96.00),
        (6.70, 92.20, 13.70, 94.00))),
    # East and South-East Asia
    Region("Hong Kong", L, ((22.15, 113.83, 22.45, 114.45), (22.45, 113.97, 22.51, 114.35))),
    Region("Macau", L, ((22.185, 113.528, 22.217, 113.565), (22.110, 113.550, 22.170, 113.600))),
    Region("Japan", L, (
        (30.90, 128.50, 33.50, 132.10), (33.50, 129.50, 34.10, 132.10), (34.05, 129.15, 34.72, 129.50),
        (33.40, 132.10, 36.00, 140.90), (32.70, 132.00, 33.40, 136.00), (32.40, 138.90, 33.40, 140.00),
        (35.90, 133.00, 36.40, 133.45), (36.00, 135.90, 41.60, 142.10), (41.30, 139.30, 45.60, 145.00),
        (42.90, 145.00, 43.50, 145.85), (24.00, 122.90, 28.60, 131.40), (28.60, 129.00, 30.90, 131.40),
        (26.50, 141.95, 27.80, 142.30))),
    Region("Singapore", L, ((1.20, 103.60, 1.43, 104.10), (1.43, 103.65, 1.47, 103.83))),
    Region("Brunei", L, ((4.00, 114.07, 5.05, 115.37),)),
    Region("Malaysia", L, (
        (1.25, 102.20, 2.80, 104.60), (2.20, 101.00, 2.80, 102.20), (2.80, 100.00, 5.70, 104.60),
        (5.70, 99.60, 6.50, 100.60), (5.70, 101.40, 6.25, 102.60), (1.20, 109.60, 2.10, 111.00),
        (1.50, 111.00, 3.80, 113.50), (2.90, 113.50, 4.90, 115.00), (4.30, 115.30, 7.40, 119.30))),
    Region("Thailand", L, (
        (5.60, 98.20, 9.50, 100.70), (5.60, 100.70, 7.20, 102.10), (9.50, 99.00, 10.50, 100.20),
        (10.50, 99.20, 11.30, 99.90), (11.30, 99.50, 12.30, 100.00), (12.30, 99.40, 15.00, 102.30),
        (13.40, 102.30, 14.40, 102.55), (11.65, 102.30, 12.30, 102.75), (15.00, 98.60, 17.80, 101.30),
        (14.40, 101.30, 17.80, 104.40), (17.80, 101.50, 17.88, 104.00), (16.55, 98.54, 16.90, 98.60),
        (14.40, 104.40, 15.90, 105.30), (15.90, 104.40, 17.60, 104.74),
        (17.80, 97.80, 19.90, 100.95), (19.90, 99.50, 20.30, 100.39), (20.30, 99.80, 20.43, 100.05))),
    Region("East Timor", L, ((-9.55, 125.00, -8.10, 127.35), (-9.50, 124.05, -9.15, 124.50))),
    Region("Christmas Island", L, ((-10.60, 105.50, -10.35, 105.75),)),
    Region("the Cocos (Keeling) Islands", L, ((-12.25, 96.80, -11.80, 96.95),)),
    Region("Indonesia", L, (
        (-6.00, 95.00, 5.90, 106.20), (-11.10, 105.00, -5.80, 125.20), (-4.30, 108.50, 4.40, 119.00),
        (-6.50, 119.00, 4.80, 129.00), (-9.20, 129.00, 1.10, 141.00), (1.00, 105.50, 4.90, 108.50))),
    # Oceania
    Region("the Solomon Islands", L, ((-12.40, 155.60, -6.80, 168.00),)),
    Region("Papua New Guinea", L, ((-9.30, 141.00, -1.00, 156.00), (-11.70, 144.00, -9.30, 155.00))),
    Region("Australia", L, (
        (-44.00, 112.80, -10.00, 154.00), (-10.75, 141.00, -9.20, 144.00), (-31.85, 159.00, -31.45, 159.30),
        (-29.20, 167.85, -28.95, 168.05))),
    Region("New Zealand", L, ((-47.40, 166.30, -34.30, 178.70), (-44.40, -177.00, -43.60, -176.10))),
    Region("Fiji", L, ((-21.10, 176.80, -12.40, 180.00), (-21.10, -180.00, -15.50, -178.00))),
    Region("Samoa", L, ((-14.10, -172.85, -13.40, -171.35),)),
    Region("Tonga", L, ((-22.40, -176.30, -15.50, -173.70),)),
    Region("the Cook Islands", L, ((-22.00, -160.50, -18.80, -157.30), (-13.50, -166.00, -8.90, -157.80))),
    Region("Niue", L, ((-19.20, -170.00, -18.90, -169.70),)),
    Region("Tokelau", L, ((-9.50, -172.60, -8.50, -171.10),)),
    Region("Tuvalu", L, ((-10.90, 176.00, -5.60, 179.90),)),
    Region("Kiribati", L, ((-2.80, 172.50, 3.50, 177.00), (-4.80, -175.00, -2.60, -170.50),
                           (-11.50, -162.50, 4.80, -150.10))),
    Region("Nauru", L, ((-0.56, 166.90, -0.50, 166.96),)),
    Region("the Pitcairn Islands", L, ((-25.10, -130.80, -23.90, -124.70),)),
    # Africa and its islands
    Region("Lesotho", L, ((-30.70, 27.00, -28.55, 29.50),)),
    Region("Eswatini", L, ((-27.35, 30.78, -25.70, 32.15),)),
    Region("South Africa", L, (
        (-34.90, 17.80, -28.70, 32.90), (-28.70, 20.00, -26.90, 32.90), (-26.90, 25.60, -25.60, 31.95),
        (-25.60, 27.00, -24.00, 31.95), (-24.00, 28.60, -22.30, 31.40), (-28.90, 16.40, -28.50, 20.00))),
    Region("Namibia", L, (
        (-28.90, 11.70, -17.40, 18.40), (-28.90, 18.40, -17.90, 20.00), (-22.00, 20.00, -17.90, 21.00),
        (-18.50, 21.00, -17.50, 25.30))),
    Region("Botswana", L, ((-26.90, 20.00, -22.00, 28.00), (-22.00, 20.00, -18.00, 26.00),
                           (-22.30, 26.00, -20.60, 28.00))),
    Region("Zimbabwe", L, ((-22.40, 25.20, -17.90, 33.10), (-17.90, 27.50, -16.60, 33.10),
                           (-16.60, 29.00, -15.60, 33.10))),
    Region("Malawi", L, ((-14.50, 32.90, -9.35, 34.80), (-17.15, 34.30, -14.40, 35.95))),
    Region("Uganda", L, (
        (-1.00, 30.00, 1.00, 34.00), (1.00, 31.05, 2.50, 34.00), (2.50, 30.88, 3.45, 34.00),
        (3.45, 31.80, 3.56, 33.50), (3.56, 32.40, 3.75, 33.50), (3.70, 33.30, 4.10, 34.00),
        (-1.33, 29.75, -1.00, 30.35))),
    Region("Kenya", L, ((-4.75, 33.90, 3.40, 41.00), (-2.30, 41.00, -1.40, 41.45), (3.40, 33.95, 4.40, 36.00))),
    Region("Tanzania", L, (
        (-9.30, 31.00, -0.99, 40.45), (-11.00, 34.60, -9.30, 40.45), (-8.50, 29.55, -4.50, 31.00),
        (-4.50, 30.60, -2.95, 31.00))),
    Region("Zambia", L, ((-18.10, 21.95, -8.20, 33.70),)),
    Region("Mozambique", L, ((-26.90, 30.20, -10.40, 41.00),)),
    Region("Mauritius", L, ((-20.55, 57.30, -19.95, 57.82), (-19.80, 63.30, -19.65, 63.55))),
    Region("the Seychelles", L, ((-10.30, 45.90, -3.70, 56.30),)),
    Region("Saint Helena, Ascension or Tristan da Cunha", L, (
        (-16.05, -5.80, -15.90, -5.60), (-8.00, -14.45, -7.85, -14.28), (-37.45, -12.75, -37.00, -12.20))),
    # The Americas
    Region("Jamaica", L, ((17.70, -78.40, 18.55, -76.15),)),
    Region("the Cayman Islands", L, ((19.25, -81.45, 19.77, -79.70),)),
    Region("the Bahamas", L, ((23.50, -79.30, 27.30, -74.30), (21.30, -76.00, 23.50, -72.70),
                              (20.85, -73.80, 21.30, -72.70))),
    Region("Turks and Caicos", L, ((21.00, -72.50, 22.00, -71.00),)),
    Region("Anguilla", L, ((18.15, -63.45, 18.30, -62.90),)),
    Region("the British Virgin Islands", L, ((18.30, -64.85, 18.78, -64.25),)),
    Region("the US Virgin Islands", L, ((17.65, -65.10, 18.42, -64.55),)),
    Region("Saint Kitts and Nevis", L, ((17.08, -62.90, 17.42, -62.52),)),
    Region("Antigua and Barbuda", L, ((16.98, -61.95, 17.75, -61.65),)),
    Region("Montserrat", L, ((16.65, -62.25, 16.83, -62.13),)),
    Region("Dominica", L, ((15.18, -61.50, 15.65, -61.22),)),
    Region("Saint Lucia", L, ((13.70, -61.08, 14.12, -60.86),)),
    Region("Saint Vincent and the Grenadines", L, ((12.55, -61.50, 13.40, -61.10),)),
    Region("Grenada", L, ((11.95, -61.85, 12.55, -61.35),)),
    Region("Barbados", L, ((13.03, -59.66, 13.34, -59.41),)),
    Region("Trinidad and Tobago", L, ((10.03, -61.95, 10.40, -60.48), (10.40, -61.80, 11.37, -60.48))),
    Region("Bermuda", L, ((32.24, -64.90, 32.40, -64.64),)),
    Region("Guyana", L, ((5.00, -60.00, 8.60, -57.15), (1.90, -59.70, 5.00, -57.15))),
    Region("Suriname", L, ((1.85, -58.10, 6.10, -54.04),)),
    Region("the Falkland Islands", L, ((-52.45, -61.45, -50.95, -57.65),)),
    # Right-hand islands in the open sea below.
    Region("Sao Tome and Principe or Annobon", R, ((-0.05, 6.40, 1.75, 7.50), (-1.50, 5.55, -1.38, 5.70))),
    Region("Easter Island or the Galapagos Islands", R, ((-27.25, -109.50, -27.00, -109.20),
                                                         (-1.50, -92.10, 0.70, -89.10))),
    Region("Hawaii", R, ((18.50, -161.00, 22.50, -154.50),)),
    Region("French Polynesia", R, ((-28.00, -155.00, -7.50, -134.00),)),
    Region("American Samoa", R, ((-14.60, -171.20, -14.10, -168.10),)),
    Region("Wallis and Futuna", R, ((-14.40, -178.30, -13.10, -176.10),)),
    # Open sea: the table cannot tell (the islands in it are listed above).
    Region("the Indian Ocean", None, ((-35.00, 60.00, 5.00, 95.00),)),
    Region("the South Atlantic", None, ((-35.00, -25.00, 4.00, 8.00),)),
    Region("the South Pacific", None, ((-45.00, -180.00, -5.00, -136.00),)),
    # The right-hand world, coarsely: last, so that every left-hand place inside wins.
    Region("North or Central America, outside its left-hand-traffic islands", R,
           ((7.00, -170.00, 72.00, -52.00),)),
    Region("Greenland", R, ((59.00, -74.00, 84.00, -10.00),)),
    Region("South America, outside Guyana, Suriname and the Falklands", R, ((-56.00, -82.00, 13.00, -34.00),)),
    Region("Europe, Africa or the Middle East, outside their left-hand-traffic countries", R,
           ((-35.00, -26.00, 82.00, 60.00),)),
    Region("Asia or the western Pacific, outside their left-hand-traffic countries", R,
           ((-11.00, 60.00, 82.00, 180.00), (-23.00, 162.00, -11.00, 171.00))),
)
"""The world in boxes, in order: where boxes overlap, the first region listed wins."""


def _region_at(lat: float, lon: float) -> Region | None:
    for region in REGIONS:
        for s, w, n, e in region.boxes:
            if s <= lat <= n and w <= lon <= e:
                return region
    return None


def _samples(lo: float, hi: float, edges: list[float]) -> list[float]:
    # One point inside each interval between the edges that cross [lo, hi]: every box
    # either holds all of such an interval or none of it, so its midpoint stands for it.
    if hi <= lo:
        return [lo]
    cuts = sorted({lo, hi, *(x for x in edges if lo < x < hi)})
    return [(a + b) / 2 for a, b in zip(cuts[:-1], cuts[1:])]


def regions_in(south: float, west: float, north: float, east: float) -> list[Region | None]:
    """The regions that a box of latitude and longitude touches, each once, in table order;
    None stands for the part of it that lies in no region.

    Args:
        south, west, north, east: the box [degrees]; ``west > east`` crosses the antimeridian.
    """
    if west > east:
        spans = [(west, 180.0), (-180.0, east)]
    else:
        spans = [(west, east)]
    lat_edges = [x for r in REGIONS for b in r.boxes for x in (b[0], b[2])]
    lon_edges = [x for r in REGIONS for b in r.boxes for x in (b[1], b[3])]
    found: list[Region | None] = []
    for w, e in spans:
        for lat in _samples(south, north, lat_edges):
            for lon in _samples(w, e, lon_edges):
                region = _region_at(lat, lon)
                if region not in found:
                    found.append(region)
    order = {id(r): k for k, r in enumerate(REGIONS)}
    return sorted(found, key=lambda r: order.get(id(r), len(REGIONS)))


def _names(regions: list[Region]) -> str:
    names = [r.name for r in regions]
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def side_of_box(south: float, west: float, north: float, east: float, what: str = "the export's bounds"
                ) -> ExpectedSide | None:
    """The traffic side of the place a box of latitude and longitude covers, from :data:`REGIONS`.

    Args:
        south, west, north, east: the box [degrees].
        what: how the reason names the box.

    Returns:
        The side and why, or None where the table cannot tell: the box touches
        places of both sides (it straddles a border), lies at sea, or lies in
        no region of the table.
    """
    # The sea around an island or a coast says nothing: only land decides, and land of both sides
    # means a border.
    regions = [r for r in regions_in(south, west, north, east) if r is not None and r.lefthand is not None]
    sides = {r.lefthand for r in regions}
    if len(sides) != 1:
        return None
    lefthand = sides.pop()
    side = "left" if lefthand else "right"
    return ExpectedSide(lefthand, f"{what} lie in {_names(regions)} ({side}-hand traffic)")


def read_extent(osm_path: str | os.PathLike) -> tuple[Box | None, str, dict[str, int]]:
    """Where an OSM XML file lies, and what its ``driving_side`` tags say.

    Returns:
        ``(box, what, tags)``: the ``<bounds>`` element's box (the first one),
        or without one the nodes' extent, or None without either; ``what``
        says which ("the export's bounds", "the export's nodes"); ``tags``
        counts the elements tagged ``driving_side`` by value.

    Raises:
        OSError, xml.etree.ElementTree.ParseError: an unreadable file.
    """
    bounds = None
    lats: list[float] = []
    lons: list[float] = []
    tags: dict[str, int] = {}
    for _, elem in ET.iterparse(Path(osm_path), events=("end",)):
        if elem.tag == "bounds" and bounds is None:
            try:
                bounds = tuple(float(elem.get(k)) for k in ("minlat", "minlon", "maxlat", "maxlon"))
            except (TypeError, ValueError):
                pass
        elif elem.tag == "bound" and bounds is None and elem.get("box"):
            try:  # osmosis writes <bound box="minlat,minlon,maxlat,maxlon"/>
                bounds = tuple(float(x) for x in elem.get("box").split(","))
            except ValueError:
                pass
            if bounds is not None and len(bounds) != 4:
                bounds = None
        elif elem.tag == "node":
            try:
                lats.append(float(elem.get("lat")))
                lons.append(float(elem.get("lon")))
            except (TypeError, ValueError):
                pass
        elif elem.tag == "tag" and elem.get("k") == "driving_side":
            value = (elem.get("v") or "").strip().lower()
            tags[value] = tags.get(value, 0) + 1
        if elem.tag in ("node", "way", "relation"):
            elem.clear()
    if bounds is not None:
        return bounds, "the export's bounds", tags
    if lats:
        return (min(lats), min(lons), max(lats), max(lons)), "the export's nodes", tags
    return None, "", tags


def expected_side(osm_path: str | os.PathLike) -> ExpectedSide | None:
    """The traffic side that an OpenStreetMap export should be imported with, and how that is known.

    A ``driving_side`` tag in the data wins where every such tag agrees;
    otherwise the export's ``<bounds>`` (or its nodes' extent) are looked up in
    :data:`REGIONS` (:func:`side_of_box`).

    Returns:
        The side and the reason ("the export's bounds lie in India (left-hand
        traffic)"), or None where it cannot tell: tags that disagree, bounds
        that straddle a border between the two sides, or lie at sea or outside
        the table, or a file without nodes.

    Raises:
        OSError, xml.etree.ElementTree.ParseError: an unreadable file.
    """
    box, what, tags = read_extent(osm_path)
    known = {v: n for v, n in tags.items() if v in ("left", "right")}
    if len(known) == 1:
        value, n = next(iter(known.items()))
        where = "one element" if n == 1 else f"{n} elements"
        return ExpectedSide(value == "left", f"the export's data says driving_side={value} (on {where})")
    if len(known) > 1 or box is None:
        return None
    return side_of_box(*box, what=what)
