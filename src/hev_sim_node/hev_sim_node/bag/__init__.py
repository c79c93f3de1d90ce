"""Bags: rosbag2 files written and read with rosbags (:mod:`hev_sim_node.bag.bagio`,
``python -m hev_sim_node.bag.bagio``), the recorder node and the replay node."""
