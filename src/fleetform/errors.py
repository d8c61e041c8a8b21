"""Exceptions a user can act on. The CLI turns every ``FleetformError`` into one line and exit 2."""

import signal

__all__ = [
    "DisconnectedFleetError",
    "FleetformError",
    "InputError",
    "SensingRangeError",
    "interrupting_signal",
]


class FleetformError(Exception):
    """Base of every error fleetform raises on purpose."""


class InputError(FleetformError, ValueError):
    """Input that cannot be used: wrong shape, NaN, overlapping robots, a malformed file."""


class SensingRangeError(InputError):
    """A report puts a neighbour beyond the sensing range (and its slack for measurement error):
    a wrong detection, or robots at another scale than the range (a profile's) is for."""


class DisconnectedFleetError(FleetformError):
    """The robots' pair graph is in several pieces, or some robot saw nobody.

    Attributes
    ----------
    components : list of list of int
        Robot ids of each connected piece of the pair graph, largest first.
    must_search : list of int
        Robots that must search for neighbours again (the paper's step (2), Section 4.1.3).
    """

    def __init__(
        self, message: str, components: list[list[int]], must_search: list[int] | None = None
    ) -> None:
        super().__init__(message)
        self.components = components
        self.must_search = must_search or []


def interrupting_signal(exc: BaseException) -> str | None:
    """The name of the signal behind an interruption: "SIGINT" for Ctrl-C's KeyboardInterrupt, the
    stop signal behind a ``SystemExit(128 + signum)`` (``fleetform._io.exit_on_signals``: SIGTERM,
    SIGHUP); None for any other exception or exit."""
    if isinstance(exc, KeyboardInterrupt):
        return "SIGINT"
    code = exc.code if isinstance(exc, SystemExit) else None
    if isinstance(code, int) and not isinstance(code, bool) and code > 128:
        try:
            return signal.Signals(code - 128).name
        except ValueError:
            return None
    return None
