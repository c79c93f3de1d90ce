"""Both paths of the DP's value update (issue 11): every test of the modules in
:data:`BOTH_PATHS` runs once with the compiled kernel (``dp_kernel``, numba) and once with
the pure-numpy fallback; the numba run is skipped where numba is not installed."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from hev_dp_planner.solver import dp_kernel

BOTH_PATHS = {'test_dp_core', 'test_dp_modal', 'test_dp_shifted'}


def _has_numba() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    name = metafunc.module.__name__.rsplit('.', 1)[-1]
    if name in BOTH_PATHS and 'dp_backend' in metafunc.fixturenames:
        metafunc.parametrize('dp_backend', ['numba', 'numpy'], indirect=True)


@pytest.fixture(autouse=True)
def dp_backend(request: pytest.FixtureRequest) -> Iterator[str | None]:
    """The kernel path the test runs with (None: the process default, for other modules)."""
    want = getattr(request, 'param', None)
    if want is None:
        yield None
        return
    if want == 'numba' and not _has_numba():
        pytest.skip('numba is not installed: the compiled path is not tested here')
    before = dp_kernel._requested
    dp_kernel.set_backend(want)
    try:
        yield want
    finally:
        dp_kernel.set_backend(before)
