"""The route's DP problem and its plan: ``problem`` (controls, stage tables, switch costs of a
vehicle on a route, eqs. 33-39), ``stage_batch`` (the same tables for many steps at once),
``table_worker`` (tables built on the second core), ``feasibility`` (steps beyond the vehicle)
and ``planning`` (``plan_route`` and ``PlanResult``). It uses the model of ``hev_sim_node`` and
the solver; it knows nothing of ROS or of the solver's internals.
"""
