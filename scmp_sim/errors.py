"""The one-line error types: what ``scmp-sim`` prints as ``scmp-sim: error: <message>`` (exit 2).

Every error that stands for bad input (a file, an option, an impossible mission, a vehicle that
does not answer) derives from :class:`UserError`; the planner's :class:`PlannerInputError` lives
in ``planner/`` and perception's :class:`PerceptionError` in ``perception/`` (they import nothing
of ``scmp_sim``): both are caught beside it.
``scmp_sim.cli.main`` catches :data:`USER_ERRORS` as one tuple, so modules raise their own
domain error with a message that names what is wrong and never re-wrap it.

Imports: ``planner.model`` and ``perception.errors`` only (both light).
"""

from __future__ import annotations

from perception.errors import PerceptionError
from planner.model import PlannerInputError


class UserError(Exception):
    """A problem with what the user asked for (bad file, bad option); printed as one line."""


#: What the command line turns into one line on stderr and exit code 2.
USER_ERRORS: tuple[type[BaseException], ...] = (UserError, PlannerInputError, PerceptionError)
