"""The daemon's statistics rings: preallocated, bounded, oldest first."""

from __future__ import annotations

import gc

import pytest

from host_daemon.stats import STATS_WINDOW, CycleStats, Ring


def test_a_ring_keeps_the_newest_samples_oldest_first() -> None:
    r = Ring(4)
    assert not r and len(r) == 0 and r.percentile(0.5) is None and list(r) == []
    for x in range(3):
        r.append(x)
    assert list(r) == [0.0, 1.0, 2.0] and r[0] == 0.0 and r[-1] == 2.0 and r[1:] == [1.0, 2.0]
    for x in range(3, 10):
        r.append(x)
    assert len(r) == 4 and r.total == 10
    assert list(r) == [6.0, 7.0, 8.0, 9.0] and r[0] == 6.0 and r[-1] == 9.0
    assert r[1:3] == [7.0, 8.0] and sorted(r) == [6.0, 7.0, 8.0, 9.0]
    with pytest.raises(IndexError):
        r[4]
    r.clear()
    assert not r and list(r) == []


def test_a_ring_gives_the_samples_since_a_mark_also_once_full() -> None:
    """`since(total)`: what came after the mark; `ring[len0:]` was empty once the ring was
    full (aecom/campaign_mqtt.py's round trips of a phase were, after 2^14 samples)."""
    r = Ring(4, [1.0, 2.0])
    mark = r.total
    assert r.since(mark) == []
    r.append(3.0)
    assert r.since(mark) == [3.0]
    for x in (4.0, 5.0, 6.0):  # full, and wrapped
        r.append(x)
    assert r.since(mark) == [3.0, 4.0, 5.0, 6.0]
    mark = r.total
    r.append(7.0)
    assert r.since(mark) == [7.0] and r[len(r):] == []  # the slice it replaces
    assert r.since(0) == [4.0, 5.0, 6.0, 7.0]  # more than the ring holds: what it holds


def test_a_ring_percentile_is_the_rank_of_the_sorted_samples() -> None:
    r = Ring(100, [float(99 - i) for i in range(150)])  # 49..-50 held, unordered in memory
    xs = sorted(r)
    for q in (0.0, 0.5, 0.99, 1.0):
        assert r.percentile(q) == xs[min(len(xs) - 1, int(q * len(xs)))]


def test_a_ring_allocates_once_and_holds_no_objects_for_the_collector() -> None:
    r = Ring(1000)
    buf = r._buf
    for x in range(5000):
        r.append(x * 0.5)
    assert r._buf is buf and buf.nbytes == 8 * 1000
    # what the collector visits in a ring: its class and a handful of untracked scalars and the
    # array, never one object per sample (a deque of floats: one per sample)
    refs = gc.get_referents(r)
    assert len(refs) < 10 and [o for o in refs if gc.is_tracked(o)] == [Ring]


def test_cycle_stats_rings_are_bounded_at_the_window() -> None:
    s = CycleStats()
    for ring in s.rings().values():
        assert ring.maxlen == STATS_WINDOW
    for i in range(STATS_WINDOW + 10):
        s.compute_us.append(float(i))
    assert len(s.compute_us) == STATS_WINDOW
    assert s.summary()["compute_us"]["p50"] == 10 + STATS_WINDOW // 2
    assert s.summary()["answer_us"]["p50"] is None
