"""Transport-loss accounting of the node's diagnostics (no ROS needed)."""

from __future__ import annotations

from semarflow_ros.diagnostics import FIX_HINT, OK, WARN, NodeStats, StreamRate

PERIOD_NS = 100_000_000  # a 10 Hz camera


def _feed(stats: NodeStats, frames: list[int], t0: float = 100.0) -> float:
    """Frames k (stamps k * period) arriving on time; returns the last arrival time."""
    t = t0
    for k in frames:
        t = t0 + k * 0.1
        stats.rates.setdefault("image", StreamRate()).add(k * PERIOD_NS, t)
        stats.images_in += 1
        stats.last_image = t
    return t


def test_stream_rate_sees_every_second_frame_missing():
    rate = StreamRate()
    for k in [0, 1, 2, 3, *range(4, 80, 2)]:  # intact, then every second frame lost
        rate.add(k * PERIOD_NS, 100.0 + k * 0.1)
    expected, received = rate.rates(107.8)
    assert abs(expected - 10.0) < 1e-6
    assert abs(received - 5.0) < 0.1
    assert rate.missing == 37  # 4 -> 78 in steps of 2


def test_stream_rate_tolerates_stamp_jitter():
    import random

    rng = random.Random(1)
    rate = StreamRate()
    stamp = 0
    for k in range(60):  # a 10 Hz camera whose stamps jitter by +-15 ms
        stamp = k * PERIOD_NS + rng.randint(-15, 15) * 1_000_000
        rate.add(stamp, 100.0 + k * 0.1)
    expected, received = rate.rates(105.9)
    assert received >= 0.9 * expected and rate.missing == 0


def test_stream_rate_restarts_on_a_clock_jump_and_ignores_pauses():
    rate = StreamRate()
    for k in range(10):
        rate.add(k * PERIOD_NS, float(k))
    rate.add(PERIOD_NS, 10.0)  # stamps jump back: measurement starts afresh
    assert rate.rates(10.0) is None
    for k in range(2, 8):
        rate.add(k * PERIOD_NS, 10.0 + k)
    rate.add(60 * PERIOD_NS, 20.0)  # a 5 s pause (camera stopped) is not 52 lost frames
    assert rate.missing == 0


def test_report_warns_on_rate_gap_and_lost_events_and_names_the_fix():
    stats = NodeStats()
    now = _feed(stats, list(range(10)) + list(range(10, 60, 3)))
    level, message, values = stats.report(False, 1.0, {}, {}, now=now)
    kv = dict(values)
    assert level == WARN and FIX_HINT in message and "receiving" in message
    assert float(kv["image_rate_received_hz"]) < 0.5 * float(kv["image_rate_expected_hz"])
    assert int(kv["image_missing"]) > 20

    healthy = NodeStats()
    now = _feed(healthy, list(range(50)))
    level, message, values = healthy.report(False, 1.0, {}, {}, now=now)
    assert level == OK and FIX_HINT not in message
    assert dict(values)["image_missing"] == "0"
    healthy.lost("image", 3)  # the middleware's message-lost QoS event
    level, message, values = healthy.report(False, 1.0, {}, {})
    assert level == WARN and "3 image" in message and FIX_HINT in message
    assert dict(values)["lost_in_transport_image"] == "3"
    healthy.incompatible("a publisher of image offers QoS this subscription cannot accept")
    level, message, values = healthy.report(False, 1.0, {}, {})
    assert "incompatible QoS" in message and dict(values)["incompatible_qos"] == "1"
