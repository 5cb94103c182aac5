"""Episode metrics on a hand-made trajectory, computed by hand."""

import math

import pytest

from leader.metrics import ACC, CUR, DEC, episode_metrics, summarise


def test_hand_made_episode():
    # 4 steps: ACC, CUR, DEC, DEC; the ego moves 3-4-5 triangle legs.
    m = episode_metrics(
        actions=[ACC, CUR, DEC, DEC],
        rewards=[-0.6, -0.5, -0.7, -20.5],
        speeds=[1.0, 2.0, 3.0, 2.0],
        positions=[(0, 0), (3, 4), (3, 4), (6, 8), (6, 9)],
        collisions=[0, 0, 0, 1],
        latencies=[0.1, 0.2, 0.3, 0.4],
    )
    assert m.steps == 4
    assert m.reward == pytest.approx(-22.3)
    assert m.collisions == 1
    assert m.collisions_per_1000_steps == pytest.approx(250.0)
    assert m.distance_m == pytest.approx(5 + 0 + 5 + 1)
    assert m.smoothness == pytest.approx(4 / 2)
    assert m.mean_speed == pytest.approx(2.0)
    assert m.latency_mean_s == pytest.approx(0.25)
    assert m.latency_p99_s == pytest.approx(0.397)


def test_no_deceleration_counts_as_one():
    m = episode_metrics([CUR] * 10, [0.0] * 10, [1.0] * 10, [(i, 0) for i in range(11)], [0] * 10, [0.01] * 10)
    assert m.smoothness == 10.0 and m.distance_m == 10.0


def test_lengths_are_checked():
    with pytest.raises(ValueError, match="positions"):
        episode_metrics([CUR], [0.0], [1.0], [(0, 0)], [0], [0.1])
    with pytest.raises(ValueError, match="rewards"):
        episode_metrics([CUR, CUR], [0.0], [1.0, 1.0], [(0, 0)] * 3, [0, 0], [0.1, 0.1])


def test_summary_two_sem():
    a = episode_metrics([CUR] * 2, [1.0, 1.0], [1, 1], [(0, 0)] * 3, [0, 0], [0.1, 0.1])
    b = episode_metrics([CUR] * 2, [2.0, 2.0], [1, 1], [(0, 0)] * 3, [1, 0], [0.1, 0.1])
    s = summarise([a, b])
    assert s["episodes"] == 2
    assert s["reward"] == pytest.approx(3.0)
    # std (ddof 1) of {2, 4} is sqrt(2); 2 * sqrt(2) / sqrt(2) = 2
    assert s["reward_2sem"] == pytest.approx(2.0)
    assert s["any_collision_share"] == 0.5
    assert s["collisions_per_1000_steps_pooled"] == pytest.approx(250.0)
    assert math.isnan(summarise([a])["reward_2sem"])
