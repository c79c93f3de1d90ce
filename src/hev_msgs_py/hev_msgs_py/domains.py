"""The ROS domains of the project's own test and benchmark graphs.

Every test that starts nodes has a number of its own, 1-101 (the range in which a Linux host
has the ports of every domain). :func:`run_domain` turns that number into the
``ROS_DOMAIN_ID`` the test uses in this run: shifted by ``HEV_DOMAIN_SHIFT`` (0-100), which
the test command picks once per run. Two test runs on one machine (two checkouts, two CI
jobs, a developer's run beside one) then do not share their domains, and within one run the
map stays one-to-one, so no two tests meet either.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

__all__ = ['DOMAIN_SHIFT_VAR', 'FIRST_DOMAIN', 'LAST_DOMAIN', 'domain_shift', 'run_domain']

DOMAIN_SHIFT_VAR = 'HEV_DOMAIN_SHIFT'
"""The environment variable that holds this run's shift (unset: 0, the domains as numbered)."""

FIRST_DOMAIN, LAST_DOMAIN = 1, 101
"""The domains the tests use: 0 is left to a user's own graph."""


def domain_shift(env: Mapping[str, str] | None = None) -> int:
    """This run's shift, from ``HEV_DOMAIN_SHIFT`` in ``env`` (default ``os.environ``).

    Raises:
        ValueError: the variable is not a whole number from 0 to 100 (the message names it).
    """
    raw = (os.environ if env is None else env).get(DOMAIN_SHIFT_VAR, '0').strip() or '0'
    try:
        shift = int(raw)
    except ValueError:
        raise ValueError(f'{DOMAIN_SHIFT_VAR} = {raw!r}: must be a whole number from 0 to '
                         f'{LAST_DOMAIN - FIRST_DOMAIN}') from None
    if not 0 <= shift <= LAST_DOMAIN - FIRST_DOMAIN:
        raise ValueError(f'{DOMAIN_SHIFT_VAR} = {shift}: must be from 0 to '
                         f'{LAST_DOMAIN - FIRST_DOMAIN}')
    return shift


def run_domain(number: int, env: Mapping[str, str] | None = None) -> int:
    """The ``ROS_DOMAIN_ID`` of the test graph ``number`` (1-101) in this run: ``number``
    shifted by :func:`domain_shift` and wrapped around within 1-101.

    Raises:
        ValueError: ``number`` is outside 1-101, or the shift is bad.
    """
    if not FIRST_DOMAIN <= int(number) <= LAST_DOMAIN:
        raise ValueError(f'test domain number = {number}: must be from {FIRST_DOMAIN} to '
                         f'{LAST_DOMAIN}')
    span = LAST_DOMAIN - FIRST_DOMAIN + 1
    return (int(number) - FIRST_DOMAIN + domain_shift(env)) % span + FIRST_DOMAIN
