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
