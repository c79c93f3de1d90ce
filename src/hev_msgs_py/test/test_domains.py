"""Test domains shifted per run (hev_msgs_py.domains)."""

from __future__ import annotations

import pytest

from hev_msgs_py.domains import domain_shift, run_domain


def test_unshifted_run_keeps_the_numbers() -> None:
    assert domain_shift({}) == 0
    assert [run_domain(n, {}) for n in (1, 33, 77, 101)] == [1, 33, 77, 101]


def test_a_shift_moves_every_test_and_stays_one_to_one() -> None:
    for shift in (1, 37, 100):
        env = {'HEV_DOMAIN_SHIFT': str(shift)}
        got = [run_domain(n, env) for n in range(1, 102)]
        assert sorted(got) == list(range(1, 102))          # a permutation of 1-101
        assert all(d != n for d, n in zip(got, range(1, 102)))
    assert run_domain(100, {'HEV_DOMAIN_SHIFT': '3'}) == 2     # wraps within 1-101
    assert run_domain(33, {'HEV_DOMAIN_SHIFT': '10'}) == 43


@pytest.mark.parametrize('value', ['x', '-1', '101', '2.5'])
def test_bad_shift_names_the_variable(value: str) -> None:
    with pytest.raises(ValueError, match='HEV_DOMAIN_SHIFT'):
        run_domain(5, {'HEV_DOMAIN_SHIFT': value})


@pytest.mark.parametrize('number', [0, 102, -3])
def test_bad_number_is_refused(number: int) -> None:
    with pytest.raises(ValueError, match='test domain number'):
        run_domain(number, {})
