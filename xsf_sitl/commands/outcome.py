"""How a command ended, and the one exit-code table of every ``xsf-sitl`` command (README, "Exit codes").

A command's result carries an :class:`Outcome`; its exit status is :func:`exit_code` of it.  The reason text
beside it (``FlySummary.reason``, ``SitlSummary.reason``) is for people; control flow reads the outcome.
"""

from __future__ import annotations

from enum import Enum
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..sitl.endpoint import EndReason


class Outcome(Enum):
    """How a command ended; the value is its line in the exit-code table."""

    DONE = "done"
    MISSION_NOT_COMPLETED = "mission not completed"
    SIMULATION_STOPPED = "simulation stopped (divergence: the last good state is kept)"
    BAD_INPUT = "bad arguments or input file"
    TIMED_OUT = "time-out (autopilot, vehicle or wall clock)"
    INTERRUPTED = "interrupted (SIGINT/SIGTERM)"


EXIT_CODES: dict[Outcome, int] = {
    Outcome.DONE: 0,
    Outcome.MISSION_NOT_COMPLETED: 1,
    Outcome.SIMULATION_STOPPED: 1,
    Outcome.BAD_INPUT: 2,
    Outcome.TIMED_OUT: 3,
    Outcome.INTERRUPTED: 130,
}


def exit_code(outcome: Outcome) -> int:
    """The process exit status of ``outcome`` (``EXIT_CODES``)."""
    return EXIT_CODES[outcome]


def first_failure(outcomes: list[Outcome]) -> Outcome:
    """The first outcome that is not DONE, else DONE: the outcome of a command that runs several flights."""
    return next((o for o in outcomes if o is not Outcome.DONE), Outcome.DONE)


def sitl_outcome(end: EndReason) -> Outcome:
    """The outcome of a run whose SITL endpoint ended for ``end`` (``serve``; ``fly`` when the endpoint ends
    before the mission does): stopped by a signal, the duration reached or the autopilot gone (PX4 shut down),
    a silent or absent autopilot, a divergence."""
    from ..sitl.endpoint import EndReason  # here: the commands that never simulate do not import the simulator

    return {
        EndReason.STOPPED: Outcome.INTERRUPTED,
        EndReason.DURATION_REACHED: Outcome.DONE,
        EndReason.AUTOPILOT_LEFT: Outcome.DONE,
        EndReason.AUTOPILOT_SILENT: Outcome.TIMED_OUT,
        EndReason.NO_AUTOPILOT: Outcome.TIMED_OUT,
        EndReason.SIMULATION_STOPPED: Outcome.SIMULATION_STOPPED,
    }[end]
