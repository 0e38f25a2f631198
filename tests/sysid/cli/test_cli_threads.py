"""The command line runs on one BLAS thread unless told otherwise (issue 28: a threaded OpenBLAS
spins on this project's small matrices)."""

from __future__ import annotations

import pytest
from threadpoolctl import threadpool_info

from sysid.cli import THREAD_VARIABLES, _blas_threads
from sysid.errors import InputError


def _blas():
    import numpy  # noqa: F401  (loads the BLAS threadpoolctl sees)

    return {i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}


@pytest.fixture
def no_thread_settings(monkeypatch):
    for v in THREAD_VARIABLES:
        monkeypatch.delenv(v, raising=False)


def test_one_thread_by_default_and_the_users_count_when_given(no_thread_settings, monkeypatch):
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=2, user_api="blas"):  # what a threaded OpenBLAS would run with
        assert 2 in _blas()
        with _blas_threads():
            assert _blas() == {1}
    monkeypatch.setenv("SYSID_BLAS_THREADS", "2")
    with _blas_threads():  # every BLAS gets at most 2 (one built for fewer threads keeps its own)
        got = _blas()
        assert 2 in got and max(got) == 2, got


def test_a_users_openblas_setting_is_left_alone(no_thread_settings, monkeypatch):
    before = _blas()
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "3")
    with _blas_threads():
        assert _blas() == before


def test_a_bad_count_is_one_line(no_thread_settings, monkeypatch):
    monkeypatch.setenv("SYSID_BLAS_THREADS", "many")
    with pytest.raises(InputError, match="SYSID_BLAS_THREADS.*whole number"):
        with _blas_threads():
            pass
