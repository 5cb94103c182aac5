"""The traffic side from where an OpenStreetMap export lies: known places, borders, the sea, tags, the real extracts."""

from __future__ import annotations

import pytest

from conftest import SUMMIT_DIR
from sim2d.traffic_side import REGIONS, expected_side, side_of_box

L, R = True, False
# (place, lat, lon, left-hand): capitals and border towns on both sides of the borders that the table draws.
PLACES = [
    ("London", 51.507, -0.128, L), ("Belfast", 54.60, -5.93, L), ("Dublin", 53.35, -6.26, L),
    ("St Helier", 49.19, -2.11, L), ("Calais", 50.95, 1.86, R), ("Cherbourg", 49.64, -1.62, R),
    ("Valletta", 35.90, 14.51, L), ("Nicosia", 35.17, 33.36, L), ("Gibraltar", 36.14, -5.35, R),
    ("Delhi", 28.656, 77.232, L), ("Kolkata", 22.57, 88.36, L), ("Imphal", 24.80, 93.94, L),
    ("Lahore", 31.55, 74.34, L), ("Peshawar", 34.01, 71.57, L), ("Kabul", 34.53, 69.17, R),
    ("Dhaka", 23.81, 90.41, L), ("Kathmandu", 27.70, 85.32, L), ("Thimphu", 27.47, 89.64, L),
    ("Lhasa", 29.65, 91.10, R), ("Yadong", 27.48, 88.90, R), ("Yangon", 16.84, 96.17, R), ("Tamu", 24.22, 94.31, R),
    ("Colombo", 6.93, 79.85, L), ("Male", 4.17, 73.51, L),
    ("Bangkok", 13.75, 100.50, L), ("Nong Khai", 17.87, 102.74, L), ("Vientiane", 17.97, 102.60, R),
    ("Mae Sot", 16.71, 98.57, L), ("Myawaddy", 16.69, 98.49, R), ("Poipet", 13.66, 102.56, R),
    ("Kuala Lumpur", 3.14, 101.69, L), ("Singapore", 1.30, 103.85, L), ("Jakarta", -6.20, 106.85, L),
    ("Dili", -8.56, 125.57, L), ("Manila", 14.60, 120.98, R), ("Davao", 7.07, 125.61, R),
    ("Hong Kong", 22.28, 114.16, L), ("Sheung Shui", 22.505, 114.12, L), ("Shenzhen", 22.54, 114.05, R),
    ("Macau", 22.19, 113.54, L), ("Zhuhai", 22.23, 113.55, R), ("Taipei", 25.03, 121.56, R),
    ("Busan", 35.18, 129.08, R), ("Tsushima", 34.20, 129.29, L), ("Tokyo", 35.68, 139.75, L),
    ("Nemuro", 43.33, 145.58, L), ("Yuzhno-Kurilsk", 44.03, 145.86, R), ("Naha", 26.21, 127.68, L),
    ("Sydney", -33.87, 151.21, L), ("Port Moresby", -9.44, 147.18, L), ("Auckland", -36.85, 174.76, L),
    ("Suva", -18.14, 178.44, L), ("Apia", -13.83, -171.76, L), ("Pago Pago", -14.28, -170.70, R),
    ("Noumea", -22.27, 166.45, R),
    ("Johannesburg", -26.20, 28.05, L), ("Maseru", -29.31, 27.48, L), ("Windhoek", -22.56, 17.08, L),
    ("Rundu", -17.93, 19.77, L), ("Gaborone", -24.65, 25.91, L), ("Harare", -17.83, 31.05, L),
    ("Maputo", -25.97, 32.57, L), ("Lusaka", -15.42, 28.28, L), ("Kitwe", -12.80, 28.21, L),
    ("Lubumbashi", -11.66, 27.48, R), ("Luanda", -8.84, 13.23, R), ("Lilongwe", -13.96, 33.79, L),
    ("Dar es Salaam", -6.79, 39.21, L), ("Kigoma", -4.88, 29.63, L), ("Bujumbura", -3.38, 29.36, R),
    ("Kigali", -1.95, 30.06, R), ("Kampala", 0.35, 32.58, L), ("Bunia", 1.56, 30.25, R), ("Juba", 4.85, 31.58, R),
    ("Nairobi", -1.29, 36.82, L), ("Mogadishu", 2.05, 45.32, R), ("Addis Ababa", 9.01, 38.76, R),
    ("Antananarivo", -18.88, 47.51, R), ("Port Louis", -20.16, 57.50, L), ("Saint-Denis", -20.88, 55.45, R),
    ("Kingston", 17.97, -76.79, L), ("Havana", 23.13, -82.38, R), ("Nassau", 25.05, -77.35, L),
    ("Charlotte Amalie", 18.34, -64.93, L), ("San Juan", 18.47, -66.11, R), ("Castries", 14.01, -60.99, L),
    ("Fort-de-France", 14.60, -61.07, R), ("Port of Spain", 10.66, -61.51, L), ("Caracas", 10.48, -66.90, R),
    ("Georgetown", 6.80, -58.16, L), ("Paramaribo", 5.85, -55.20, L), ("Cayenne", 4.92, -52.31, R),
    ("New York", 40.71, -74.00, R), ("Stanley", -51.70, -57.85, L), ("Beijing", 39.93, 116.43, R),
]


@pytest.mark.parametrize("place,lat,lon,lefthand", PLACES, ids=[p[0] for p in PLACES])
def test_known_places_get_their_side(place, lat, lon, lefthand):
    got = side_of_box(lat - 0.004, lon - 0.004, lat + 0.004, lon + 0.004)  # a city block's export
    assert got is not None and got.lefthand is lefthand, got
    assert got.reason.startswith("the export's bounds lie in ") and f"({got.side}-hand traffic)" in got.reason


def test_the_reason_names_the_country():
    assert side_of_box(28.654, 77.230, 28.657, 77.233).reason == "the export's bounds lie in India (left-hand traffic)"
    assert side_of_box(51.562, -1.773, 51.563, -1.770).reason == ("the export's bounds lie in the United Kingdom "
                                                                  "(left-hand traffic)")


def test_a_border_the_sea_and_nowhere_cannot_tell():
    assert side_of_box(22.49, 114.05, 22.56, 114.12) is None  # Hong Kong and Shenzhen
    assert side_of_box(17.85, 102.55, 18.00, 102.75) is None  # Nong Khai and Vientiane across the Mekong
    assert side_of_box(50.90, 1.30, 51.15, 1.90) is None  # Dover and Calais
    assert side_of_box(-20.0, 80.0, -19.9, 80.1) is None  # the Indian Ocean
    assert side_of_box(-60.0, 0.0, -59.9, 0.1) is None  # the Southern Ocean, in no box at all
    # The sea around an island says nothing: Malta with its coast is still Malta.
    assert side_of_box(35.80, 14.30, 36.15, 14.70).lefthand is True


def test_a_box_across_the_antimeridian_and_a_single_point():
    assert side_of_box(-16.8, 179.9, -16.7, -179.9).reason.endswith("Fiji (left-hand traffic)")
    assert side_of_box(28.65, 77.23, 28.65, 77.23).lefthand is True


def test_every_box_is_a_box():
    for region in REGIONS:
        for s, w, n, e in region.boxes:
            assert -90 <= s < n <= 90 and -180 <= w < e <= 180, region.name


def osm_text(bounds: str = "", tags: str = "", lat: float = 28.655, lon: float = 77.231) -> str:
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<osm version="0.6">\n{bounds}'
            f'  <node id="1" lat="{lat}" lon="{lon}"/>\n  <node id="2" lat="{lat}" lon="{lon + 0.002}"/>\n'
            f'  <way id="1"><nd ref="1"/><nd ref="2"/><tag k="highway" v="primary"/>{tags}</way>\n</osm>\n')


def test_an_export_is_read_from_its_bounds_its_nodes_or_its_tags(tmp_path):
    osm = tmp_path / "x.osm"
    # The bounds win over the nodes (here the nodes lie in Delhi, the bounds in Swindon).
    osm.write_text(osm_text('  <bounds minlat="51.562" minlon="-1.773" maxlat="51.563" maxlon="-1.770"/>\n'))
    assert expected_side(osm).reason == "the export's bounds lie in the United Kingdom (left-hand traffic)"
    osm.write_text(osm_text('  <bound box="39.92,116.42,39.93,116.43" origin="osmosis"/>\n'))
    assert expected_side(osm).lefthand is False
    osm.write_text(osm_text())
    assert expected_side(osm).reason == "the export's nodes lie in India (left-hand traffic)"
    # An explicit driving_side tag wins over the place; tags that disagree tell nothing.
    osm.write_text(osm_text(tags='<tag k="driving_side" v="right"/>'))
    assert expected_side(osm).lefthand is False
    assert expected_side(osm).reason == "the export's data says driving_side=right (on one element)"
    osm.write_text(osm_text(tags='<tag k="driving_side" v="right"/><tag k="driving_side" v="left"/>'))
    assert expected_side(osm) is None
    osm.write_text('<osm version="0.6"></osm>')
    assert expected_side(osm) is None


# The SUMMIT simulator's extracts (as ../shared/maps/summit may hold them) and their places' sides.
SUMMIT_SIDES = [("magic", L), ("meskel_square", R), ("highway", L), ("chandni_chowk", L), ("beijing", R),
                ("shibuya", L), ("shi_men_er_lu", R)]


@pytest.mark.parametrize("name,lefthand", SUMMIT_SIDES, ids=[n for n, _ in SUMMIT_SIDES])
def test_the_real_summit_extracts_get_their_side(name, lefthand):
    osm = SUMMIT_DIR / f"{name}.osm"
    if not osm.is_file():
        pytest.skip(f"{osm} not found (the SUMMIT extracts: ../shared/maps/summit beside the checkout, "
                    "or set LEADER_SUMMIT_DIR)")
    got = expected_side(osm)
    assert got is not None and got.lefthand is lefthand, got
