"""Time ranges of ``--start``/``--end``: parsing the bounds and resolving them against a log.

A bound is either relative, seconds from the log's start (``12.5``: the earliest log time of
any message, what ``pvreplay info`` prints as ``start``), or absolute: ``@`` and Unix
seconds (``@1700000012.5``) or ISO 8601 text (``2023-11-14T22:13:32.5Z``; no zone means
UTC). Bounds are inclusive and compared with the *log time* of each color message, the
time readers index and seek on. Times are integer nanoseconds; decimal text is converted
exactly (no float rounding of ``@1700000012.5``).
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Mapping
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from typing import Any

from pvreplay.errors import InputError

_NS = 1_000_000_000
_HINT = "seconds from the log's start (12.5), @unix seconds (@1700000012.5) or ISO 8601"


@dataclass(frozen=True, slots=True)
class Bound:
    """One parsed bound: ``ns`` from the log's start (``relative``) or since the Unix epoch."""

    ns: int
    relative: bool
    text: str

    def absolute(self, log_start_ns: int | None) -> int | None:
        """The bound in log time (ns); None for a relative bound of a log without messages."""
        if not self.relative:
            return self.ns
        return None if log_start_ns is None else log_start_ns + self.ns


def _seconds_ns(text: str, what: str) -> int:
    try:
        value = Decimal(text)
    except InvalidOperation:
        raise InputError(f"{what}: cannot read {text!r} as a time", hint=_HINT) from None
    if not value.is_finite():
        raise InputError(f"{what}: {text!r} is not a finite time", hint=_HINT)
    return int((value * _NS).to_integral_value())


def _datetime_ns(when: dt.datetime) -> int:
    if when.tzinfo is None:
        when = when.replace(tzinfo=dt.UTC)
    delta = when - dt.datetime(1970, 1, 1, tzinfo=dt.UTC)
    return (delta.days * 86_400 + delta.seconds) * _NS + delta.microseconds * 1_000


def parse_bound(value: Any, what: str = "--start") -> Bound | None:
    """Parse one bound (``None`` stays None); a bad value is one ``InputError`` naming ``what``."""
    if value is None:
        return None
    if isinstance(value, dt.datetime):
        return Bound(_datetime_ns(value), False, value.isoformat())
    if isinstance(value, bool):
        raise InputError(f"{what}: {value!r} is not a time", hint=_HINT)
    if isinstance(value, int | float):
        bound = Bound(_seconds_ns(repr(value), what), True, repr(value))
    else:
        text = str(value).strip()
        if text.startswith("@"):
            return Bound(_seconds_ns(text[1:], what), False, text)
        try:
            Decimal(text)
        except InvalidOperation:
            try:
                when = dt.datetime.fromisoformat(text)
            except ValueError:
                raise InputError(f"{what}: cannot read {text!r} as a time", hint=_HINT) from None
            return Bound(_datetime_ns(when), False, text)
        bound = Bound(_seconds_ns(text, what), True, text)
    if bound.ns < 0:
        raise InputError(f"{what}: {bound.text} s is before the log's start", hint=_HINT)
    return bound


@dataclass(frozen=True, slots=True)
class TimeRange:
    """``--start``/``--end`` as given; ``resolve`` turns them into log times for one log."""

    start: Bound | None = None
    end: Bound | None = None

    @classmethod
    def of(cls, start: Any = None, end: Any = None) -> TimeRange | None:
        """Parse both bounds; None when neither is given (the whole log)."""
        if isinstance(start, TimeRange):
            return start
        rng = cls(parse_bound(start, "--start"), parse_bound(end, "--end"))
        if rng.start is None and rng.end is None:
            return None
        if (
            rng.start is not None
            and rng.end is not None
            and rng.start.relative == rng.end.relative
            and rng.end.ns < rng.start.ns
        ):
            raise InputError(f"--end {rng.end.text} is before --start {rng.start.text}")
        return rng

    def resolve(self, log_start_ns: int | None) -> tuple[int | None, int | None]:
        """``(start_ns, end_ns)`` in log time, None for an open side."""
        lo = None if self.start is None else self.start.absolute(log_start_ns)
        hi = None if self.end is None else self.end.absolute(log_start_ns)
        return lo, hi

    def as_dict(self, log_start_ns: int | None) -> dict[str, Any]:
        """What ``summary.json`` records: the bounds as given and in log time (ns)."""
        lo, hi = self.resolve(log_start_ns)
        return {
            "start": None if self.start is None else self.start.text,
            "end": None if self.end is None else self.end.text,
            "start_ns": lo,
            "end_ns": hi,
            "log_start_ns": log_start_ns,
            "applies_to": "log time of each color message, inclusive",
        }


def contains(t_ns: int, lo: int | None, hi: int | None) -> bool:
    """``lo <= t_ns <= hi`` with open sides."""
    return (lo is None or t_ns >= lo) and (hi is None or t_ns <= hi)


def time_range_of(value: Any) -> Any:
    """A ``io.timerange.TimeRange`` (or None: the whole log) from one or a ``(start, end)`` pair.

    Raises:
        InputError: a bound that is not a time, or an end before the start.
    """
    return value if isinstance(value, TimeRange | None) else TimeRange.of(*value)


def read_options(config: Any, topics: Mapping[str, str | None] | None, time_range: Any) -> Any:
    """The reader options of ``config`` with the topic overrides and the time range, if any."""
    import dataclasses

    return dataclasses.replace(config.read_options(topics), time_range=time_range_of(time_range))
