"""Bring-up of the HEV node graph: the launcher as an importable module.

* :mod:`hev_bringup.graph` - start recorder, planner (or the ECMS) and plant for one route as
  processes from their installed executables, wait for the route's end, stop them, summarise
  the bag (:func:`~hev_bringup.graph.run_graph`); both planner models and ``hev-compare``
  (:func:`~hev_bringup.graph.run_comparison`); the pieces for tests and benchmarks that act
  on the nodes while a route runs (:class:`~hev_bringup.graph.GraphSpec`,
  :func:`~hev_bringup.graph.start_graph`, :func:`~hev_bringup.graph.stop_process`, ...) and
  the command line (:func:`~hev_bringup.graph.main`, run by ``launch_scripts/run_graph.py``).

The package sits above the three others: it starts their executables (found in the ament
index, as ``ros2 run`` finds them) and reads bags with ``hev_sim_node``; nothing imports it
but the scripts, tests and benchmarks of the workspace. This package imports nothing on its
own.
"""
