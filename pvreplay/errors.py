"""One exception tree for pvreplay, mapped to exit codes in one place (``cli.py``).

Every failure a user can cause (a broken file, a missing topic, a bad option) is a
``PvreplayError`` whose ``str()`` is one line that names the file, the problem and what to
do. Anything else escaping to the CLI is a bug in pvreplay.
"""

from __future__ import annotations

from pathlib import Path


class PvreplayError(Exception):
    """Base of every error pvreplay raises on purpose; ``exit_code`` is what the CLI returns."""

    exit_code: int = 2

    def __init__(self, message: str, *, path: str | Path | None = None, hint: str | None = None) -> None:
        self.message = message
        self.path = None if path is None else str(path)
        self.hint = hint
        super().__init__(self.line())

    def line(self) -> str:
        """The one-line text shown after ``error:``."""
        text = f"{self.path}: {self.message}" if self.path else self.message
        if self.hint:
            text += f" ({self.hint})"
        return text


class InputError(PvreplayError):
    """Bad usage or unreadable input: exit code 2."""


class LogFormatError(InputError):
    """The file is not a log pvreplay can read: empty, random bytes, bad magic, no bag files."""


class TopicError(InputError):
    """A topic that is needed is absent (none for color, or one named on the command line)."""


class MessageDefinitionError(InputError):
    """A needed topic's message type has no usable definition."""


class UnsupportedEncodingError(InputError):
    """A chosen topic carries an image encoding or serialization pvreplay cannot decode."""


class ConfigError(InputError):
    """An unknown key or an out-of-range value in the configuration."""


class DecodeError(PvreplayError):
    """One message inside a readable log could not be decoded.

    Not fatal for a run: the frame that needed the message gets a status such as
    ``decode_error`` and the replay goes on.
    """


class WorkFailedError(PvreplayError):
    """The work ran but produced nothing useful (e.g. no frame could be processed): exit 1."""

    exit_code = 1
