"""The test processes' own settings (tests/conftest.py): what collection imported is frozen out of the
garbage collector's walks, full collections are rarer, and a test's garbage is still collected."""

from __future__ import annotations

import gc
import weakref


class _Node:
    pass


def test_collection_is_frozen_and_full_collections_are_rarer():
    assert gc.get_freeze_count() > 10_000  # the libraries and test modules collection imported
    assert gc.get_threshold()[2] == 100


def test_a_cycle_made_in_a_test_is_still_collected():
    a, b = _Node(), _Node()
    a.other, b.other = b, a
    gone = weakref.ref(a)
    del a, b
    gc.collect()
    assert gone() is None
