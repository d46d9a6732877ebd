"""The injected delay, without I/O: time in, items out."""

import pytest

from common.core.delay import DelayLine


def test_fixed_delay_delivers_exactly_when_due_in_order():
    line = DelayLine(0.5)
    for i in range(10):
        line.send(i, i * 0.01)
    assert line.receive(0.499) == []
    assert line.next_due() == pytest.approx(0.5)
    assert line.receive(0.5) == [0]
    assert line.receive(0.545) == [1, 2, 3, 4]
    assert line.receive(10.0) == [5, 6, 7, 8, 9]
    assert line.next_due() is None


def test_zero_delay_is_delivered_on_the_same_tick():
    line = DelayLine(0.0)
    line.send("x", 1.0)
    assert line.receive(1.0) == ["x"]


def test_loss_and_jitter_are_reproducible_from_the_seed():
    def run(seed):
        line = DelayLine(0.01, jitter_s=0.005, loss=0.3, seed=seed)
        for i in range(1000):
            line.send(i, i * 0.001)
        return line.receive(100.0), line.dropped
    a, b = run(7), run(7)
    assert a == b
    assert 200 < a[1] < 400
    assert a[0] == sorted(a[0])  # FIFO unless reordering is asked for
    assert run(8) != a


def test_reordering_link_can_overtake():
    line = DelayLine(0.01, jitter_s=0.02, seed=1, reorder=True)
    for i in range(200):
        line.send(i, i * 0.001)
    got = line.receive(10.0)
    assert sorted(got) == list(range(200)) and got != list(range(200))


def test_bad_parameters_are_refused():
    for kw in ({"delay_s": -1}, {"jitter_s": -1}, {"loss": 1.0}):
        with pytest.raises(ValueError):
            DelayLine(**kw)


def test_a_long_fifo_delivers_as_a_plain_queue_would_across_its_compactions():
    """The FIFO is two lists read from a head index and compacted now and then (at 1024
    delivered items and more): over thousands of items in flight, sent and taken at random
    ticks, it gives exactly what a plain queue of (due, item) gives, in order, and its length
    and next due time agree at every step."""
    import random
    from collections import deque
    rnd = random.Random(5)
    for delay, jitter in ((0.0, 0.0), (0.5, 0.0), (1.0, 0.005), (2.0, 0.02)):
        line = DelayLine(delay, jitter_s=jitter, seed=11)
        shadow = random.Random(11)  # the line's own draws, replayed
        ref: deque = deque()
        last = float("-inf")
        t, n = 0.0, 0
        for _ in range(12000):
            t += 1 / 1600
            for _ in range(rnd.choice((0, 1, 1, 1, 2, 3))):
                line.send(n, t)
                due = t + delay + (shadow.uniform(0.0, jitter) if jitter else 0.0)
                last = due = max(due, last)
                ref.append((due, n))
                n += 1
            if rnd.random() < 0.9:  # now and then a tick takes nothing (a stalled receiver)
                limit = t + 0.5 / 1600
                want = []
                while ref and ref[0][0] <= limit:
                    want.append(ref.popleft()[1])
                assert line.receive(t, 1 / 1600) == want
            assert len(line) == len(ref)
            assert line.next_due() == (ref[0][0] if ref else None)
        assert line.receive(t + 10.0) == [i for _, i in ref]
        assert len(line) == 0 and line.next_due() is None
