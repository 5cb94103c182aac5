"""Crowd settings and the natural distribution over intentions."""

import numpy as np
import pytest

from sim2d import crowd, intentions


def test_from_table_checks_keys_and_values():
    cfg = crowd.CrowdConfig.from_table({"num_cars": 5, "p_cut_in": 0.3})
    assert cfg.num_cars == 5 and cfg.p_cut_in == 0.3 and cfg.num_bikes == 25
    with pytest.raises(ValueError, match="num_trucks"):
        crowd.CrowdConfig.from_table({"num_trucks": 3})
    for bad in ({"num_cars": -1}, {"num_cars": 2.5}, {"p_turn": 1.5}, {"p_lane_change": 0.6, "p_cut_in": 0.5},
                {"spawn_radius": 10.0, "spawn_inner_radius": 20.0}, {"pref_speed_pedestrian": 0.4}):
        with pytest.raises(ValueError):
            crowd.CrowdConfig.from_table(bad)
    assert crowd.PAPER_CROWD.targets == (75, 25, 10)


def _probs(kinds, **rates):
    r = dict(p_turn=0.2, p_lane_change=0.1, p_cut_in=0.05, p_cross=0.1) | rates
    out = np.zeros(6)
    crowd.natural_probs(np.array(kinds + [-1] * (6 - len(kinds))), len(kinds), r["p_turn"], r["p_lane_change"],
                        r["p_cut_in"], r["p_cross"], out)
    return out


def test_natural_distribution():
    S, T, L, C = intentions.STRAIGHT, intentions.TURN, intentions.LANE_CHANGE, intentions.CUT_IN
    p = _probs([S, T, T, L, C])
    assert p.sum() == pytest.approx(1.0)
    assert p[0] > 0.5 and p[1] == p[2] and p[3] == pytest.approx(0.1) and p[4] == pytest.approx(0.05)
    assert _probs([S])[0] == 1.0
    # Raising the rare rate raises the rare intention's probability.
    assert _probs([S, C], p_cut_in=0.4)[1] == pytest.approx(0.4)
    w = _probs([intentions.WALK, intentions.CROSS], p_cross=0.3)
    assert w[:2] == pytest.approx([0.7, 0.3])
    assert crowd.sample_index(np.array([0.2, 0.5, 0.3]), 3, 0.69) == 1
    assert crowd.sample_index(np.array([0.2, 0.5, 0.3]), 3, 0.999999) == 2


def test_crowd_overrides_parse_and_name_what_is_wrong():
    from sim2d.crowd import STRESS_OVERRIDES, parse_overrides

    assert parse_overrides("") == {}
    assert parse_overrides(" stress ") == STRESS_OVERRIDES
    got = parse_overrides("p_inattentive=0.2,num_cars=30", "--x")
    assert got == {"p_inattentive": 0.2, "num_cars": 30} and isinstance(got["num_cars"], int)
    with pytest.raises(ValueError, match=r"--x: unknown crowd setting 'cars'"):
        parse_overrides("cars=3", "--x")
    with pytest.raises(ValueError, match=r"--x: 'num_cars=2.5'.*non-negative integer|--x: CrowdConfig.num_cars"):
        parse_overrides("num_cars=2.5", "--x")
