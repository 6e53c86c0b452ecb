"""The frame prefetcher yields the same items in order, hands errors over, and stops cleanly."""

import threading

import pytest

from staf_deploy.prefetch import prefetched


def test_same_items_in_order():
    assert list(prefetched(iter(range(100)), depth=3)) == list(range(100))


def test_an_error_while_producing_is_raised_at_its_place():
    def items():
        yield 1
        yield 2
        raise ValueError("corrupt")

    got = []
    with pytest.raises(ValueError, match="corrupt"):
        for item in prefetched(items()):
            got.append(item)
    assert got == [1, 2]


def test_a_consumer_that_stops_early_leaves_no_thread_behind():
    before = threading.active_count()
    for item in prefetched(iter(range(1000)), depth=2):
        if item == 3:
            break
    assert threading.active_count() == before
