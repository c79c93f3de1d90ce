"""The plant: the model behind the plant's command and clock rules, its ROS node, and the
node plumbing every node of the workspace shares (parameter specs, signals, ``run_node``).

:mod:`~hev_sim_node.plant.plant_core` and :mod:`~hev_sim_node.plant.node_params` are pure;
rclpy only in :mod:`~hev_sim_node.plant.plant_node` and :mod:`~hev_sim_node.plant.ros_executor`.
"""
