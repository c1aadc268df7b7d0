"""The host's one exception hierarchy.

Every error a user can act on derives from :class:`PendulumError`; the command line prints it as one line
(``pendulum CMD: error: ...``) with exit code 2, never a traceback.  Anything else is a bug and keeps its
traceback.  The library layers raise the specific classes below; none of them mentions a command-line flag
(the CLI adds that context where it matters).

    PendulumError
    ├── UserError             a command-line mistake (bad option combination, unwritable output)
    ├── FirmwareDefsError     a firmware definition file is missing or malformed
    ├── CoreBuildError        the firmware core did not compile for the simulated board
    ├── ModelError            a model file is missing, malformed or physically invalid
    │   └── DeriveError       a Lagrangian is malformed (bad expression, unknown symbol)
    ├── DesignError           a requested design is impossible or its inputs invalid
    ├── ParamFileError        a parameter file or value is invalid
    ├── LogFileError          a telemetry log cannot be read
    │   └── IdentifyError     a log does not hold what the identification asks of it (kind, length, frames)
    ├── ProtocolError         bytes that are not a valid frame or message
    └── BoardError            talking to the board went wrong
        ├── BoardTimeout      no (valid) answer in time
        ├── BoardNotFound     no port given and none detected
        ├── PortBusy          another program has the port open
        ├── ProtocolMismatch  another protocol version or parameter table
        ├── BoardRefused      the board is in a state that forbids the request (named, with the next step)
        └── NackError         the board refused a command (host.link.client)

The value-like errors also derive from :class:`ValueError`, so library callers that catch ValueError keep working.
"""

from __future__ import annotations


class PendulumError(Exception):
    """A condition the user can act on: printed as one line, exit code 2."""


class UserError(PendulumError):
    """A command-line mistake the user can fix."""


class FirmwareDefsError(PendulumError):
    """A firmware definition file is missing or has a malformed line."""


class CoreBuildError(PendulumError, RuntimeError):
    """The firmware core did not compile."""


class ModelError(PendulumError, ValueError):
    """A model file is missing, malformed or physically invalid."""


class DeriveError(ModelError):
    """A Lagrangian model is malformed (bad expression, unknown symbol, ...)."""


class DesignError(PendulumError, ValueError):
    """The requested design is impossible or the inputs are invalid."""


class ParamFileError(PendulumError, ValueError):
    """A parameter file or value is invalid."""


class LogFileError(PendulumError, ValueError):
    """A log file that cannot be read."""


class IdentifyError(LogFileError):
    """A log that cannot serve the identification asked of it: wrong kind, too short, cut short, frames lost."""


class ProtocolError(PendulumError, ValueError):
    """Bytes that are not a valid frame or message."""


class BoardError(PendulumError):
    """Anything that went wrong talking to the board; one line, fit for the user."""


class BoardTimeout(BoardError, TimeoutError):
    """No (valid) answer within the deadline."""


class BoardNotFound(BoardError):
    """No port given and none detected."""


class PortBusy(BoardError):
    """The serial port is open in another program (another pendulum command, a serial monitor)."""


class ProtocolMismatch(BoardError):
    """The board speaks another protocol version or has another parameter table."""


class BoardRefused(BoardError):
    """The board's state forbids the request; the message names the state and the next step."""
