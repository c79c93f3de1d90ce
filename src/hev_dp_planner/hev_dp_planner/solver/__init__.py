"""The generic DP solver: stage tables in, value function and policy out.

It knows no vehicle: ``dp_core`` (the 1-D Bellman recursion of a SoC grid), ``dp_modal`` (extra
discrete states: tables per from-state and to-state), ``dp_shifted`` (switch prices as a jump of
the state), ``dp_kernel`` with ``dp_kernel_numba`` (compiled hull work, numpy fallback) and
``dp_reference`` (the brute-force reference the tests compare against).
"""
