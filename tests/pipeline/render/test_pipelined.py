"""Drawing in one thread while encoding in another: every item once, in order, and an error in
either stage stops both and is raised in the caller's thread."""

import threading

import pytest

from pipeline.render.pipelined import run_pipelined


def test_every_item_reaches_the_consumer_in_order_in_another_thread():
    seen_in: set[int] = set()

    def consume(items):
        out = []
        for item in items:
            seen_in.add(threading.get_ident())
            out.append(item * item)
        return out

    assert run_pipelined(range(50), consume, depth=3) == [i * i for i in range(50)]
    assert seen_in and threading.get_ident() not in seen_in


def test_a_consumer_error_stops_the_producer_and_is_raised_here():
    produced = []

    def items():
        for i in range(1000):
            produced.append(i)
            yield i

    def consume(stream):
        for item in stream:
            if item == 5:
                raise ValueError("bad frame 5")

    with pytest.raises(ValueError, match="bad frame 5"):
        run_pipelined(items(), consume, depth=2)
    # The producer ran at most a queue's worth ahead of the failure, not to the end.
    assert len(produced) < 20


def test_a_producer_error_reaches_the_consumer_which_cleans_up_then_the_error_is_raised():
    cleaned = []

    def items():
        yield 1
        yield 2
        raise RuntimeError("renderer lost")

    def consume(stream):
        try:
            return sum(stream)
        finally:
            cleaned.append(True)        # e.g. a half-written file removed

    with pytest.raises(RuntimeError, match="renderer lost"):
        run_pipelined(items(), consume)
    assert cleaned == [True]


def test_a_consumer_that_stops_early_returns_its_result():
    def consume(stream):
        return next(iter(stream))

    assert run_pipelined(iter(range(10_000)), consume, depth=2) == 0
