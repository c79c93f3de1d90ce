"""Analysis: a recorded run against the plan or another run (``hev-compare``) and its report.

Pure (numpy, rosbags through :mod:`hev_sim_node.bag.bagio`, matplotlib); no rclpy.
"""
