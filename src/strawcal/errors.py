"""One exception hierarchy for strawcal; the CLI maps each class to an exit code."""

from __future__ import annotations


class StrawcalError(Exception):
    """Base class of every error strawcal reports to a user (never a traceback)."""

    exit_code = 1


class ConfigError(StrawcalError):
    """Raised when a configuration value, key or override breaks a rule.

    The message names the key, the value, the rule and the fix.
    """

    exit_code = 2


class OptionError(ConfigError):
    """Raised when a command-line option's value breaks a rule that a stage checks (``--target``,
    ``--budget``, ``--tolerance-percent``): bad input, so the exit code of click's own option
    errors, not an analysis that failed.
    """


class InputError(StrawcalError):
    """Raised when an input file (responses CSV, image, dump, lab data) is unusable."""

    exit_code = 2


class SimulationError(StrawcalError):
    """Raised when LIGGGHTS cannot be run at all (missing binary, unwritable run dir), or when
    the runs a command needs before its own failed (the density match's fill-only runs).

    A simulation that runs and fails is *not* an exception: it is a RunResult with a
    status and a reason. ``log_path`` and ``log_tail`` point at the evidence.

    Exit code 7, not 3: 3 says a result was written that is not the one wanted (a run that
    failed and is recorded, a calibration not verified), and the Makefile goes on to the
    report after it; this error leaves nothing to report.
    """

    exit_code = 7

    def __init__(self, message: str, log_path: str | None = None, log_tail: str = ""):
        super().__init__(message)
        self.log_path = log_path
        self.log_tail = log_tail


class MeasurementError(StrawcalError):
    """Raised when no repose angle can be extracted (no pile, uniform image, cut pile)."""

    exit_code = 4


class AnalysisError(StrawcalError):
    """Raised when a design or fit is impossible (singular, too few runs, constant response)."""

    exit_code = 5


class CampaignLockedError(StrawcalError):
    """Raised when another process holds the campaign lock."""

    exit_code = 6


EXIT_RESULT_NOT_WANTED = 3
"""A command's exit code when it wrote its result but not the one wanted: a run that failed
and is recorded, a calibration or verification that is not verified. The Makefile goes on to
the report after it, so no error class may share it."""

EXIT_INTERRUPTED = 130  # the shell's code for a Ctrl-C (128 + SIGINT)


def exit_codes() -> dict[int, str]:
    """Each exit code of the command line and what it says, from the classes' own codes.

    >>> exit_codes()[SimulationError.exit_code]
    'LIGGGHTS could not run what the command needs (not found, not startable, no run folder, a failed density match)'
    """
    return {0: "done (for verify, calibrate and campaign: verified)",
            ConfigError.exit_code: "bad input: a value, key, option or file that breaks a rule",
            EXIT_RESULT_NOT_WANTED: "written, but not the result wanted: a run failed (recorded), "
                                    "or the calibration is not verified",
            MeasurementError.exit_code: "no repose angle could be measured from an image",
            AnalysisError.exit_code: "the data cannot carry the analysis (too few heaps, singular)",
            CampaignLockedError.exit_code: "another process holds the campaign",
            SimulationError.exit_code: "LIGGGHTS could not run what the command needs (not found, "
                                       "not startable, no run folder, a failed density match)",
            EXIT_INTERRUPTED: "interrupted; finished runs are kept, rerun to resume"}
