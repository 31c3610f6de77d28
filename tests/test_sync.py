"""Unit tests of the stamp synchronizer shared by the node and the bag replay."""

import random

import pytest

from semarflow_core.errors import InputError
from semarflow_core.sync import StampSynchronizer, SyncedPair, pair_break

MS = 1_000_000


def feed(sync, events):
    out = []
    for topic, stamp in events:
        out += sync.add(topic, stamp, f"{topic[0]}{stamp // MS}")
    return out


def test_exact_match_pairs_immediately_in_either_order():
    s = StampSynchronizer(0.0, 10)
    assert s.add("image", 100 * MS, "i") == []
    assert s.add("semantic", 100 * MS, "s") == [SyncedPair(100 * MS, "i", "s")]
    assert s.add("semantic", 200 * MS, "s2") == []
    assert s.add("image", 200 * MS, "i2") == [SyncedPair(200 * MS, "i2", "s2")]
    assert s.pending("image") == s.pending("semantic") == 0
    assert s.pairs == 2


def test_zero_tolerance_drops_mismatched_stamps():
    s = StampSynchronizer(0.0, 10)
    out = feed(s, [("image", 100 * MS), ("semantic", 101 * MS), ("image", 101 * MS)])
    assert [p.stamp_ns for p in out] == [101 * MS]
    assert s.dropped["image"] == 1


def test_newer_semantic_within_tolerance_pairs_at_once():
    s = StampSynchronizer(0.005, 10)
    s.add("image", 100 * MS, "i")
    out = s.add("semantic", 103 * MS, "s")
    assert out == [SyncedPair(100 * MS, "i", "s")]  # later maps can only be farther


def test_older_semantic_waits_for_the_next_one():
    s = StampSynchronizer(0.005, 10)
    assert s.add("semantic", 97 * MS, "s97") == []
    assert s.add("image", 100 * MS, "i100") == []  # a closer map may still come
    out = s.add("semantic", 101 * MS, "s101")  # closer -> s97 dropped, s101 paired
    assert out == [SyncedPair(100 * MS, "i100", "s101")]
    assert s.dropped["semantic"] == 1


def test_older_semantic_taken_when_next_is_farther():
    s = StampSynchronizer(0.005, 10)
    feed(s, [("semantic", 98 * MS), ("image", 100 * MS)])
    out = s.add("semantic", 133 * MS, "s133")
    assert [(p.stamp_ns, p.semantic) for p in out] == [(100 * MS, "s98")]
    assert s.pending("semantic") == 1


def test_unmatchable_items_are_dropped_and_counted():
    s = StampSynchronizer(0.002, 10)
    out = feed(s, [("image", 0), ("image", 33 * MS), ("semantic", 40 * MS), ("image", 66 * MS),
                   ("semantic", 66 * MS)])
    assert [p.stamp_ns for p in out] == [66 * MS]
    assert s.dropped == {"image": 2, "semantic": 1}


def test_buffers_are_bounded_when_semantics_stop_and_recovery_follows():
    s = StampSynchronizer(0.001, 5)
    for k in range(100):
        assert s.add("image", k * 33 * MS, k) == []
        assert s.pending("image") <= 5
    assert s.overflow["image"] == 95
    # the semantic stream resumes: old images are dropped, new ones pair again
    out = feed(s, [("semantic", 100 * 33 * MS), ("image", 100 * 33 * MS)])
    assert [p.stamp_ns for p in out] == [3300 * MS]
    assert s.pending("image") == 0 and s.pending("semantic") == 0


def test_out_of_order_dropped_and_big_backwards_jump_resets():
    s = StampSynchronizer(0.0, 10, jump_reset_s=1.0)
    feed(s, [("image", 5000 * MS), ("semantic", 5000 * MS)])
    assert s.add("image", 4990 * MS, "late") == []
    assert s.out_of_order["image"] == 1 and "not newer" in s.last_rejected
    assert s.add("image", 5000 * MS, "dup") == []  # duplicate stamp
    assert s.out_of_order["image"] == 2
    # a jump back of 5 s (restarted bag): buffers cleared, new timeline accepted
    out = feed(s, [("image", 0), ("semantic", 0)])
    assert [p.stamp_ns for p in out] == [0]
    assert s.resets == 1  # the reset also forgets the semantic stream's last stamp
    assert s.last_jump_ns == 5000 * MS  # how far back (the frame stream's log line)


def test_without_semantics_every_image_is_a_pair():
    s = StampSynchronizer(0.0, 3, require_semantic=False)
    assert s.add("image", 1, "a") == [SyncedPair(1, "a", None)]
    assert s.add("semantic", 2, "x") == []
    assert s.add("image", 2, "b") == [SyncedPair(2, "b", None)]
    assert s.add("image", 2, "b") == []


def test_each_item_used_once_and_matches_are_within_tolerance_random():
    rng = random.Random(0)
    tol = 0.004
    s = StampSynchronizer(tol, 50)
    events = []
    for k in range(300):
        t = k * 33 * MS
        events.append((t + rng.randint(-10, 10) * 100_000, "image", t))
        if rng.random() > 0.1:
            events.append((t + rng.randint(0, 50) * MS, "semantic", t + rng.randint(-3, 3) * MS))
    events.sort(key=lambda e: e[0])  # arrival order: semantics are late (segmenter latency)
    out = []
    for _, topic, stamp in events:
        out += s.add(topic, stamp, stamp)
    assert len(out) > 200
    imgs = [p.image for p in out]
    sems = [p.semantic for p in out]
    assert imgs == sorted(set(imgs)) and sems == sorted(set(sems))
    assert all(abs(p.image - p.semantic) <= tol * 1e9 for p in out)
    assert all(p.stamp_ns == p.image for p in out)


@pytest.mark.parametrize("kwargs", [dict(tolerance_s=-1, queue_size=3),
                                    dict(tolerance_s=0, queue_size=0),
                                    dict(tolerance_s=float("nan"), queue_size=3)])
def test_invalid_settings_rejected(kwargs):
    with pytest.raises(InputError):
        StampSynchronizer(**kwargs)


def test_unknown_topic_rejected():
    with pytest.raises(InputError):
        StampSynchronizer(0, 3).add("depth", 0, None)


def test_flush_pairs_the_last_image_whose_map_came_first():
    s = StampSynchronizer(0.01, 10)
    events = []
    for k in range(3):  # each map 3 ms before its image
        events += [("semantic", (100 * k - 3) * MS + 1000 * MS), ("image", (100 * k + 1000) * MS)]
    out = feed(s, events)
    assert [p.image for p in out] == ["i1000", "i1100"]  # the last one waits for a closer map
    last = s.flush()
    assert [(p.image, p.semantic) for p in last] == [("i1200", "s1197")]
    assert s.pending("image") == 0 and s.flush() == []


def test_pair_break_is_the_one_rule_for_gaps_and_clock_jumps():
    assert pair_break(1000 * MS, 1100 * MS, 0.5) is None
    back = pair_break(10_000 * MS, 1_000 * MS, 0.5)
    assert back.kind == "backwards" and "9.000 s" in back.reason
    assert pair_break(1000 * MS, 1000 * MS, 0.5).kind == "backwards"  # duplicate stamp
    gap = pair_break(1000 * MS, 1600 * MS, 0.5)
    assert gap.kind == "gap" and "max_frame_gap 0.5 s" in gap.reason
