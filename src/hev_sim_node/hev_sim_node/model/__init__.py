"""The model: parameters, component maps, battery, dynamics, integrator, routes, fits.

Pure (numpy, scipy, PyYAML; no rclpy). Imports nothing from the other rooms of
``hev_sim_node`` except :mod:`hev_sim_node.errors`. ``data/`` holds the vehicle file and the
component fits (:func:`hev_sim_node.model.params.default_vehicle_path`).
"""
