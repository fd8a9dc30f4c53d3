"""Errors the command line turns into exit codes without a traceback (SPEC section 8).

``StrepInputError`` (and subclasses) -> exit 2, bad input or usage.
``PlanInfeasible`` -> exit 1, the plan is infeasible; the output still explains why.
"""

from __future__ import annotations


class StrepError(Exception):
    """Base of the project's own errors."""

    exit_code = 2


class StrepInputError(StrepError):
    """Bad input: a broken file, a pixel off the image, a hole in the depth, a missing reply."""

    exit_code = 2


class PlanInfeasible(StrepError):
    """No grasp candidate gives a feasible plan."""

    exit_code = 1
