"""Checks of a vehicle's component models that the file loaders cannot make on their own.

:func:`hev_sim_node.model.components.load_component_fits` checks every key of a fits file (types,
finite numbers, positive axis scales, increasing domains). What it cannot see from the keys
alone is a fitted curve that leaves its physical range between the vehicle's limits, e.g. a
user's wide-open-throttle fit that dips below 0 Nm somewhere between idle and maximum
speed; the engine model clips such a curve to 0, which would silently make the engine
unusable there. :func:`check_components` samples the curve and raises instead.

The plant and the planner nodes call it at start (a bad file exits with code 2 and one line
naming the key, the speed and the value).
"""

from __future__ import annotations

import numpy as np

from .components import Components
from ..errors import FitDataError
from .params import RPM_TO_RAD_S

__all__ = ['check_components', 'N_SAMPLES']

N_SAMPLES = 512
"""Speeds sampled between idle and maximum engine speed."""


def check_components(components: Components, source: str = '') -> None:
    """Raise :class:`FitDataError` when the engine torque curve is negative or not finite.

    The fitted curve ``T_wot0`` (before the engine model clips it at 0) is evaluated at
    :data:`N_SAMPLES` engine speeds from idle to maximum speed, mapped onto the fit's speed
    axis as the engine model does (speed / ``map_speed_scale``, clamped to the fitted range).

    Args:
        components: the loaded engine, MG1 and MG2 models.
        source: the fits file, for the message (default: the file the fits came from).
    """
    engine = components.engine
    fit = engine.fit
    where = source or components.fits.source
    w = np.linspace(engine.idle_speed_rad_s, engine.max_speed_rad_s, N_SAMPLES)
    lo, hi = fit.wot_speed_domain_rad_s
    w_map = np.clip(w / engine.speed_scale, lo, hi)
    with np.errstate(over='ignore', invalid='ignore'):     # an overflow is reported below
        raw = engine.torque_scale * fit.wot(fit.wot_speed(w_map), np.zeros_like(w_map))
    bad = ~np.isfinite(raw) | (raw < 0.0)
    if np.any(bad):
        i = int(np.argmax(bad))
        rpm = w[i] / RPM_TO_RAD_S
        prefix = f'{where}: ' if where else ''
        raise FitDataError(
            f'{prefix}engine.max_torque: the torque curve is {raw[i]:.6g} Nm at {rpm:.0f} rpm, '
            f'below zero between idle ({engine.params.idle_speed_rpm:g} rpm) and maximum speed '
            f'({engine.params.max_speed_rpm:g} rpm); fix the fit (fit_component_maps) or the '
            'engine speed limits')
