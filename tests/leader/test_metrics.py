"""Episode metrics on a hand-made trajectory, computed by hand; the at-fault rule case by case."""

import math

import pytest

from leader import metrics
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


def test_at_fault_is_given_when_recorded_and_none_when_not():
    args = ([CUR] * 4, [0.0] * 4, [1.0] * 4, [(0, 0)] * 5, [0, 2, 0, 1], [0.1] * 4)
    m = episode_metrics(*args, at_fault_collisions=[0, 1, 0, 1])
    assert m.collisions == 3 and m.at_fault_collisions == 2
    assert m.at_fault_per_1000_steps == pytest.approx(500.0)
    old = episode_metrics(*args)
    assert old.collisions == 3 and old.at_fault_collisions is None and old.at_fault_per_1000_steps is None
    with pytest.raises(ValueError, match="at_fault_collisions"):
        episode_metrics(*args, at_fault_collisions=[0, 1])
    with pytest.raises(ValueError, match="at-fault"):
        episode_metrics(*args, at_fault_collisions=[0, 3, 0, 1])  # more at fault than collided


def test_summary_of_at_fault_with_its_two_sem_and_none_for_old_rows():
    a = episode_metrics([CUR] * 2, [1.0, 1.0], [1, 1], [(0, 0)] * 3, [1, 1], [0.1, 0.1], at_fault_collisions=[1, 0])
    b = episode_metrics([CUR] * 2, [2.0, 2.0], [1, 1], [(0, 0)] * 3, [1, 0], [0.1, 0.1], at_fault_collisions=[0, 0])
    s = summarise([a, b])
    # per 1000 steps: 500 and 0 -> mean 250, std (ddof 1) 250 sqrt(2), 2 SEM 500
    assert s["at_fault_per_1000_steps"] == pytest.approx(250.0)
    assert s["at_fault_per_1000_steps_2sem"] == pytest.approx(500.0)
    assert s["at_fault_per_1000_steps_pooled"] == pytest.approx(250.0)
    assert s["collisions_per_1000_steps"] == pytest.approx(750.0)  # all collisions, as before
    # A run log's row from before the at-fault count: no field at all.
    old = {k: v for k, v in b.to_dict().items() if not k.startswith("at_fault")}
    mixed = summarise([a.to_dict(), old])
    assert mixed["at_fault_per_1000_steps"] is None and mixed["at_fault_per_1000_steps_2sem"] is None
    assert mixed["at_fault_collisions"] is None and mixed["at_fault_per_1000_steps_pooled"] is None
    assert mixed["collisions_per_1000_steps"] == pytest.approx(750.0)


# ---------------------------------------------------------------------- where a contact lies
@pytest.mark.parametrize("xy, bearing, face", [
    ((5.0, 0.0), 0.0, "front"),
    ((-5.0, 0.0), 180.0, "rear"),
    ((0.0, 2.0), 90.0, "left"),
    ((0.0, -2.0), -90.0, "right"),
    # 3 m ahead and 2 m left of a 4.5 x 1.8 box: 0.75 m beyond the front, 1.1 m beyond the left side.
    ((3.0, 2.0), math.degrees(math.atan2(2.0, 3.0)), "left"),
    ((3.0, 1.0), math.degrees(math.atan2(1.0, 3.0)), "front"),
])
def test_contact_face_by_hand(xy, bearing, face):
    assert metrics.contact_face((0.0, 0.0), 0.0, 4.5, 1.8, xy) == (pytest.approx(bearing), face)


def test_contact_face_follows_the_ego_heading_and_position():
    # Heading north from (10, 10): a point 3 m east of it is on its right.
    b, face = metrics.contact_face((10.0, 10.0), math.pi / 2, 4.5, 1.8, (13.0, 10.0))
    assert b == pytest.approx(-90.0) and face == "right"


# ---------------------------------------------------------------------- the at-fault rule, case by case
MOVING = 4.0  # [m/s]
STOPPED = 0.2  # [m/s]


def test_the_thresholds_are_what_the_rule_documents():
    assert metrics.STOPPED_SPEED == 0.5 and metrics.EGO_SHARE == 0.5
    assert STOPPED < metrics.STOPPED_SPEED <= MOVING


@pytest.mark.parametrize("face", metrics.FACES)
def test_a_stopped_ego_that_is_struck_is_not_at_fault(face):
    # (a) An agent drives into a standing ego, at any face (the front too: a pedestrian walking into it).
    assert not metrics.at_fault(STOPPED, face, ego_closes=0.05, agent_closes=1.2)
    # The same contact while the ego moves is at fault at its front, and only there.
    assert metrics.at_fault(MOVING, face, ego_closes=0.05, agent_closes=1.2) == (face == "front")


def test_a_stopped_ego_that_creeps_into_a_standing_agent_is_at_fault():
    # Under the stopped speed, but its own motion closed the gap: it was not struck.
    assert metrics.at_fault(STOPPED, "front", ego_closes=0.06, agent_closes=0.0)


def test_rear_ended_in_lane_is_not_at_fault():
    # (b) A faster agent behind closes on the moving ego's rear; the ego's own motion opened the gap.
    assert not metrics.at_fault(MOVING, "rear", ego_closes=-1.3, agent_closes=2.0)


def test_driving_into_a_slower_leader_is_at_fault():
    # (c) The ego closes on a slower agent ahead, which pulls away a little (its motion opened the gap).
    assert metrics.at_fault(MOVING, "front", ego_closes=1.3, agent_closes=-0.4)
    # Ahead of a standing one, and while braking to just above the stopped speed.
    assert metrics.at_fault(metrics.STOPPED_SPEED, "front", ego_closes=0.4, agent_closes=0.0)


@pytest.mark.parametrize("face", ("left", "right"))
def test_side_contact_is_at_fault_when_the_ego_closed_more_of_the_gap(face):
    # (d) Sweeping into an agent beside it (the ego's motion closed more) against being side-struck.
    assert metrics.at_fault(MOVING, face, ego_closes=0.6, agent_closes=0.2)
    assert not metrics.at_fault(MOVING, face, ego_closes=0.2, agent_closes=0.6)
    assert not metrics.at_fault(MOVING, face, ego_closes=-0.1, agent_closes=0.5)
    assert metrics.at_fault(MOVING, face, ego_closes=0.5, agent_closes=-0.1)


def test_the_closing_share_splits_at_its_constant():
    # With both positive, the ego closed it when its share of the sum is above EGO_SHARE.
    total = 1.0
    above, below = metrics.EGO_SHARE + 0.01, metrics.EGO_SHARE - 0.01
    assert metrics.ego_closed(above * total, (1 - above) * total)
    assert not metrics.ego_closed(below * total, (1 - below) * total)
    assert not metrics.ego_closed(0.0, 0.0)


def test_an_unknown_face_is_refused():
    with pytest.raises(ValueError, match="face"):
        metrics.at_fault(MOVING, "roof", 1.0, 0.0)
