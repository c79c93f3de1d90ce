"""Model demo: drive a route with simple fixed rules through all three modes.

    demo [--cycle nedc|japan_10_15|PATH] [--vehicle FILE] [--soc0 0.6]
         [--coefficients consistent|paper]

Prints distance, fuel, km/L, final SoC, mode counts, clutch energy loss, the speed-tracking
error and the energy-balance residual of the integration:

    residual = [int (P_machines - P_road - P_brake - P_driveline) dt - E_clutch] - (KE_end - KE_0)

relative to the machine work, which checks the model and the integrator end to end.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .battery import battery_power_w
from .cycles import get_cycle
from .dynamics import Mode, clutches_of
from ..errors import HevModelError
from .limited_demand import limited_demand
from .params import RPM_TO_RAD_S, load_vehicle_params
from .simulation import Command, PlantState, Powertrain

__all__ = ['RuleController', 'main', 'run_rules']


@dataclass(frozen=True)
class RuleController:
    """Fixed rules: EV at low speed and when braking, power-split at moderate speed with the
    engine at a fixed operating point, parallel at high speed. Torques for the motor, the
    generator and the brake come from the demand-torque inversion (30)-(32)."""

    split_speed_m_s: float = 8.0
    parallel_speed_m_s: float = 27.0
    split_omega_e_rpm: float = 1600.0
    split_tau_e_nm: float = 60.0
    parallel_tau_e_nm: float = 100.0
    max_domega_e_rad_s2: float = 150.0

    def command(self, pt: Powertrain, state: PlantState, v_next_m_s: float, step_index: int,
                dt_s: float) -> Command:
        p = pt.params
        v = state.v_m_s
        a = (v_next_m_s - v) / dt_s
        if a < -0.05 or v_next_m_s < self.split_speed_m_s:
            mode = Mode.EV
        elif v_next_m_s > self.parallel_speed_m_s:
            mode = Mode.PARALLEL
        else:
            mode = Mode.SPLIT
        tau_e, w_e, dwe = 0.0, 0.0, 0.0
        idle = p.engine.idle_speed_rpm * RPM_TO_RAD_S
        if mode == Mode.PARALLEL:
            w_e = pt.model.parallel_engine_speed_rad_s(v)
            if w_e >= idle:
                tau_e = min(self.parallel_tau_e_nm, float(pt.components.engine.max_torque_nm(w_e)))
        elif mode == Mode.SPLIT:
            w_e = state.omega_e_rad_s if state.mode == Mode.SPLIT else 0.0
            target = self.split_omega_e_rpm * RPM_TO_RAD_S
            dwe = float(np.clip((target - w_e) / dt_s, -self.max_domega_e_rad_s2,
                                self.max_domega_e_rad_s2))
            if w_e >= idle:
                tau_e = min(self.split_tau_e_nm, float(pt.components.engine.max_torque_nm(w_e)))
        ld = limited_demand(pt.model, mode, v, a, tau_e_nm=tau_e, omega_e_rad_s=w_e,
                            domega_e_rad_s2=dwe, charge_limit_w=p.battery.max_charge_power_w)
        tau_m, tau_g = float(ld.tau_m_nm), float(ld.tau_g_nm)
        w_m, w_g = float(ld.omega_m_rad_s), float(ld.omega_g_rad_s)
        if mode == Mode.SPLIT and tau_g * w_g > 0.0:
            # MG1 motoring (spinning the engine up): keep it within half the battery's limit
            half = 0.5 * float(pt.battery.power_limits_w(state.soc)[0])
            gen = pt.components.generator
            mag = _bisect_to_limit(lambda t: float(t * abs(w_g) + gen.loss_w(t, abs(w_g))),
                                   abs(tau_g), half)
            tau_g = float(np.sign(tau_g)) * mag
        tau_m = self._battery_limited_motor_torque(pt, tau_m, w_m, tau_g, w_g, state.soc)
        u_c1, u_c2 = clutches_of(mode)
        return Command(u_c1, u_c2, tau_e, tau_g, tau_m, float(ld.tau_b_nm))

    @staticmethod
    def _battery_limited_motor_torque(pt: Powertrain, tau_m: float, w_m: float, tau_g: float,
                                      w_g: float, soc: float) -> float:
        """Reduce a motoring torque until the battery power is within its discharge limit."""
        c = pt.components
        limit = float(pt.battery.power_limits_w(soc)[0])
        return _bisect_to_limit(
            lambda t: float(battery_power_w(t, w_m, tau_g, w_g, c.motor, c.generator)),
            tau_m, limit)


def _bisect_to_limit(power: Callable[[float], float], torque: float, limit_w: float) -> float:
    """Largest torque in [0, torque] whose power stays at or below limit_w (bounded bisection)."""
    if torque <= 0.0 or power(torque) <= limit_w:
        return torque
    lo, hi = 0.0, torque
    if power(lo) > limit_w:
        return 0.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if power(mid) <= limit_w else (lo, mid)
    return lo


@dataclass(frozen=True)
class DemoResult:
    distance_km: float
    fuel_g: float
    km_per_l: float
    soc_initial: float
    soc_final: float
    mode_counts: dict[str, int]
    clutch_loss_j: float
    speed_rms_error_m_s: float
    speed_max_error_m_s: float
    energy_residual_rel: float
    machine_work_j: float
    wall_s: float


def run_rules(cycle_name: str = 'nedc', vehicle: str | None = None, soc0: float = 0.6,
              coefficients: str = 'consistent', controller: RuleController | None = None,
              method: str = 'solve_ivp') -> DemoResult:
    """Drive the route with :class:`RuleController` and return the totals (``method``: the
    integrator of :meth:`Powertrain.step`)."""
    t0 = time.perf_counter()
    params = load_vehicle_params(vehicle)
    cycle = get_cycle(cycle_name, dt_s=1.0)
    pt = Powertrain(params, coefficients=coefficients)  # type: ignore[arg-type]
    ctl = controller or RuleController()
    state = pt.initial_state(soc0)
    ke0 = float(pt.model.kinetic_energy_j(state.mode, state.omega_e_rad_s, state.v_m_s))
    energy = np.zeros(4)
    counts = {m.name.lower(): 0 for m in Mode}
    errors = []
    distance = 0.0
    v = cycle.speed_m_s
    for k in range(v.size - 1):
        u = ctl.command(pt, state, float(v[k + 1]), k, 1.0)
        counts[u.mode.name.lower()] += 1
        v_before = state.v_m_s
        res = pt.step(state, u, 1.0, method=method)
        state = res.state
        energy += res.energy_j
        distance += 0.5 * (v_before + state.v_m_s)
        errors.append(state.v_m_s - v[k + 1])
    ke1 = float(pt.model.kinetic_energy_j(state.mode, state.omega_e_rad_s, state.v_m_s))
    e_mach, e_road, e_brake, e_loss = energy
    residual = (e_mach - e_road - e_brake - e_loss - state.clutch_loss_j) - (ke1 - ke0)
    err = np.asarray(errors)
    litres = state.fuel_g / params.cost.fuel_density_g_per_l
    return DemoResult(distance / 1000.0, state.fuel_g,
                      (distance / 1000.0) / litres if litres > 0 else float('inf'),
                      soc0, state.soc, counts, state.clutch_loss_j,
                      float(np.sqrt(np.mean(err ** 2))), float(np.max(np.abs(err))),
                      float(residual / max(abs(e_mach), 1.0)), float(e_mach),
                      time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='demo', description=__doc__.split('\n\n')[0])
    parser.add_argument('--cycle', default='nedc', help='nedc, japan_10_15 or a CSV file')
    parser.add_argument('--vehicle', default=None, help='vehicle parameter YAML')
    parser.add_argument('--soc0', type=float, default=0.6, help='initial SoC (default 0.6)')
    parser.add_argument('--coefficients', choices=('consistent', 'paper'), default='consistent')
    args = parser.parse_args(argv)
    try:
        r = run_rules(args.cycle, args.vehicle, args.soc0, args.coefficients)
    except HevModelError as exc:
        print(f'demo: error: {exc}', file=sys.stderr)
        return 2
    print(f'route {args.cycle}: rule-based drive through all three modes '
          f'({args.coefficients} coefficients)')
    print(f'  distance            {r.distance_km:9.3f} km')
    print(f'  fuel                {r.fuel_g:9.1f} g   ({r.km_per_l:.2f} km/L)')
    print(f'  SoC                 {r.soc_initial:9.4f} -> {r.soc_final:.4f}')
    print('  steps per mode      ' + ', '.join(f'{k} {v}' for k, v in r.mode_counts.items()))
    print(f'  clutch energy loss  {r.clutch_loss_j:9.1f} J')
    print(f'  speed error         rms {r.speed_rms_error_m_s:.4f} m/s, '
          f'max {r.speed_max_error_m_s:.4f} m/s')
    print(f'  energy residual     {r.energy_residual_rel:.2e} of {r.machine_work_j / 1e6:.3f} MJ '
          'machine work')
    print(f'  wall time           {r.wall_s:9.2f} s')
    return 0


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
