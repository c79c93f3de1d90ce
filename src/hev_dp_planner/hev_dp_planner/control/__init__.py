"""Commands at run time: ``planner_core`` (the DP policy at the measured state, no ROS),
``predictor`` (the plant's next state), ``closed_loop`` and ``gap_breakdown`` (the loop in one
process), ``ecms_core`` (the causal ECMS), and the thin ROS nodes ``planner_node``,
``ecms_node`` with their parameters (``planner_params``).
"""
