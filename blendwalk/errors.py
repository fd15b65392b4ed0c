"""Errors the app reports as one line with exit code 2."""

from __future__ import annotations

import drivers
import planner
import retarget
import sim

__all__ = ["USER_ERRORS", "UserError"]


class UserError(Exception):
    """A mistake in what the user asked for (bad path, unknown name...)."""


# Everything a user can cause through input; the CLI prints these without a traceback.
USER_ERRORS: tuple[type[BaseException], ...] = (UserError, planner.PlannerError, retarget.RetargetError,
                                                drivers.DriverError, sim.SimError)
