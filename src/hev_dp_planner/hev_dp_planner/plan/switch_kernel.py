"""The switch costs' spin integration compiled (issue 11), with the numpy path as reference.

:meth:`SwitchCosts._spin <hev_sim_node.model.switching.SwitchCosts._spin>` integrates the
engine speed along a step (16 midpoint steps) with MG1's loss map, the engine's drag and its
idle fuel at every midpoint: most of the drivable formulation's stage-table time. The batch
tables (:mod:`~hev_dp_planner.plan.stage_batch`) evaluate it for every (step, engine-speed
column) of a chunk; :func:`integrate` does the same integration in one compiled loop per
element (``switch_kernel_numba.integrate``), the same floating-point operations in the same
order, so it agrees with the numpy path to the bit (``test_switch_kernel.py`` holds the two
equal on both paths).

Which path runs follows :mod:`hev_dp_planner.solver.dp_kernel`: ``HEV_DP_KERNEL=numpy``
(or ``dp_kernel.set_backend('numpy')``) the numpy path; ``numba`` the kernel; ``auto``
the kernel once the process has loaded numba (else numpy, with the same numbers). The
engine-speed state's table builder loads it when it is made (:func:`preload`: its solver
loads numba anyway), before a table worker forks, so that both processes have it.

The machine loss (:func:`machine_loss`, ``ElectricMachine.loss_w`` of arrays) is compiled
the same way for the other switch prices (:meth:`SwitchCosts.split_speed_change`, MG2's
extra power of a spin).
"""

from __future__ import annotations

import math
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from hev_sim_node.model.components import (FIRING_FRACTION_OF_IDLE, FRICTION_RAMP_RAD_S,
                                           RAD_S_TO_RPM)
from hev_dp_planner.solver import dp_kernel

if TYPE_CHECKING:   # pragma: no cover
    from hev_sim_node.model.components import ElectricMachine, PolyTerms
    from hev_sim_node.model.switching import SwitchCosts

__all__ = ['integrate', 'machine_loss', 'kernel_ready', 'preload', 'constants']

FloatArray = npt.NDArray[np.float64]

_module: ModuleType | None = None
_N_CONSTANTS = 33
_SPEED_TOL = 1e-9   # components._SPEED_TOL


def _load() -> ModuleType:
    """The compiled module, its functions compiled (first process after an install) or
    loaded from the disk cache once, on tiny arrays."""
    global _module
    if _module is None:
        dp_kernel._load(required=True)    # numba's import as the DP's kernel makes it
        from hev_dp_planner.plan import switch_kernel_numba as mod
        one = np.ones(1)
        i1 = np.zeros(1, dtype=np.int64)
        mod.integrate(one, one, one, one, one, one, 1, np.ones(_N_CONSTANTS), i1, i1, one,
                      i1, i1, one, i1, i1, one, np.empty(1), np.empty(1))
        mod.machine_loss(one, one, np.ones(_N_CONSTANTS), i1, i1, one, i1, i1, one,
                         np.empty(1))
        _module = mod
    return _module


def preload() -> None:
    """With ``auto``: load numba now (when it is installed) for a problem whose solver will
    load it anyway (the engine-speed state's, :mod:`~hev_dp_planner.solver.dp_shifted`),
    so that a table worker forked afterwards has it too. Other modes: nothing (``numba``
    loads on first use, ``numpy`` never)."""
    if dp_kernel._requested == 'auto' and dp_kernel._load(required=False) is not None:
        _load()


def kernel_ready() -> bool:
    """Whether :func:`integrate` takes the compiled path now (see the module's docstring);
    with ``auto`` it never loads numba itself."""
    req = dp_kernel._requested
    if req == 'numpy':
        return False
    if req == 'numba':
        return True
    return dp_kernel._module is not None


def _terms(poly: PolyTerms) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ei = np.array([i for i, _ in poly.exponents], dtype=np.int64)
    ej = np.array([j for _, j in poly.exponents], dtype=np.int64)
    return ei, ej, np.asarray(poly.coefficients, dtype=np.float64)


def constants(sw: SwitchCosts, dt_s: float, n_points: int, fuelled: bool
              ) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """The kernel's constants for ``sw`` (each formed as the numpy path forms it) and the
    exponents and coefficients of MG1's two loss polynomials and of the fuel map."""
    from hev_dp_planner.plan import switch_kernel_numba as K   # only names, no numba call
    k = np.zeros(_N_CONSTANTS)
    c = sw.model.split_matrix()
    k[K.K_C00] = c[0, 0]
    k[K.K_K1] = 1 + sw._eps1
    h = dt_s / n_points
    k[K.K_H] = h
    k[K.K_HH] = 0.5 * h
    k[K.K_FUELLED] = 1.0 if fuelled else 0.0
    eng = sw.components.engine
    e = eng.params
    k[K.K_F_RPM] = RAD_S_TO_RPM / 1000.0
    k[K.K_F_C0], k[K.K_F_C1], k[K.K_F_C2] = e.fmep_c0_bar, e.fmep_c1_bar, e.fmep_c2_bar
    k[K.K_F_VD] = e.displacement_l * 1e-3
    k[K.K_F_4PI] = 4.0 * math.pi
    k[K.K_F_RAMP] = FRICTION_RAMP_RAD_S
    idle = eng.idle_speed_rad_s
    k[K.K_FADE_LO] = FIRING_FRACTION_OF_IDLE * idle
    k[K.K_FADE_SPAN] = (1.0 - FIRING_FRACTION_OF_IDLE) * idle
    gen = sw.components.generator
    fit = gen.fit
    _machine_constants(k, gen)
    ef = eng.fit
    k[K.K_E_TS], k[K.K_E_SS] = eng.torque_scale, eng.speed_scale
    k[K.K_E_TSS] = eng.torque_scale * eng.speed_scale
    k[K.K_E_LO], k[K.K_E_HI] = ef.fuel_speed_domain_rad_s
    k[K.K_E_SP_OFF], k[K.K_E_SP_SCALE] = ef.fuel_speed.offset, ef.fuel_speed.scale
    t0 = max(0.0 / eng.torque_scale, 0.0)
    k[K.K_E_T0] = (t0 - ef.fuel_torque.offset) / ef.fuel_torque.scale
    k[K.K_E_FIRING] = idle * (1.0 - _SPEED_TOL)
    return k, _terms(fit.symmetric) + _terms(fit.power_sign) + _terms(ef.fuel)


def _machine_constants(k: np.ndarray, machine: ElectricMachine) -> None:
    """The slots K_G_* of the kernel's constants for ``machine`` (MG1 or MG2)."""
    from hev_dp_planner.plan import switch_kernel_numba as K
    fit = machine.fit
    k[K.K_G_TS], k[K.K_G_SS] = machine.torque_scale, machine.speed_scale
    k[K.K_G_TSS] = machine.torque_scale * machine.speed_scale
    k[K.K_G_TMAX], k[K.K_G_PMAX] = fit.envelope_max_torque_nm, fit.envelope_max_power_w
    k[K.K_G_CORNER] = fit.envelope_max_power_w / fit.envelope_max_torque_nm
    k[K.K_G_FTS], k[K.K_G_FSS] = fit.torque_scale, fit.speed_scale
    k[K.K_G_WDOM] = fit.speed_domain_max_rad_s


def machine_loss(machine: ElectricMachine, tau_nm: npt.ArrayLike,
                 omega_rad_s: npt.ArrayLike) -> FloatArray:
    """``machine.loss_w(tau_nm, omega_rad_s)`` compiled (arrays broadcast; the same
    numbers to the bit)."""
    mod = _load()
    tau, omega = np.broadcast_arrays(np.asarray(tau_nm, dtype=float),
                                     np.asarray(omega_rad_s, dtype=float))
    shape = tau.shape
    k = np.zeros(_N_CONSTANTS)
    _machine_constants(k, machine)
    fit = machine.fit
    out = np.empty(tau.size)
    mod.machine_loss(np.ascontiguousarray(tau).ravel(), np.ascontiguousarray(omega).ravel(),
                     k, *_terms(fit.symmetric), *_terms(fit.power_sign), out)
    return out.reshape(shape)


def integrate(sw: SwitchCosts, w0: FloatArray, tau_g: FloatArray, a: float | FloatArray,
              v: float | FloatArray, p_m: FloatArray, dt_s: float, n_points: int,
              fuelled: bool) -> tuple[FloatArray, FloatArray]:
    """``SwitchCosts._integrate`` compiled: the battery energy and the fuel of w0's shape."""
    mod = _load()
    e1 = sw._eps1
    c = sw.model.split_matrix()
    g = sw.model.g_rf
    shape = w0.shape
    # the terms of the numpy path's expressions, formed as it forms them
    x_g = (1 + e1) * tau_g
    y_a = c[0, 1] * np.asarray(a, dtype=float)
    w_gv = e1 * g * np.asarray(v, dtype=float)
    flat = [np.ascontiguousarray(np.broadcast_to(x, shape), dtype=np.float64).ravel()
            for x in (w0, x_g, y_a, tau_g, w_gv, p_m)]
    k, polys = constants(sw, dt_s, n_points, fuelled)
    energy = np.empty(flat[0].size)
    fuel = np.empty(flat[0].size)
    mod.integrate(*flat, n_points, k, *polys, energy, fuel)
    return energy.reshape(shape), fuel.reshape(shape)
