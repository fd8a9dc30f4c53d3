"""Task-constrained trajectory optimization of the Panda (paper Sec. III.E).

Public entry points (import the submodules; this package stays import-light):

- :func:`strep.optimize.ik.solve_ik` — damped-least-squares IK of the TCP.
- :func:`strep.optimize.select.select_grasp` — one SQP solve per grasp candidate,
  feasibility and the cheapest choice (:class:`strep.optimize.result.Selection`).
- :func:`strep.optimize.sqp.optimize_candidate` — the SQP for one grasp.
- :class:`strep.optimize.settings.OptimizerSettings` — weights with units, limits.
"""
