"""The model: parameters, component maps, battery, dynamics, integrator, routes, fits.

Pure (numpy, scipy, PyYAML; no rclpy). Imports nothing from the other rooms of
``hev_sim_node`` except :mod:`hev_sim_node.errors`. ``data/`` holds the vehicle file and the
component fits (:func:`hev_sim_node.model.params.default_vehicle_path`).

The limited demand (speeds, demand torques (30)-(32), machine limits, brake share), which
every controller and the DP use, is re-exported here:
:func:`~hev_sim_node.model.limited_demand.limited_demand`.
"""

from .limited_demand import LimitedDemand, limited_demand, machine_speeds_rad_s

__all__ = ['LimitedDemand', 'limited_demand', 'machine_speeds_rad_s']
