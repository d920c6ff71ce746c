"""A controller at its own rate in a log replayed frame by frame (``servo.rate_hz``, ``nmpc.rate_hz``).

The authors' servo node publishes at 20 Hz (``ros::Rate loop_rate(20)``,
visual_servo_space_null.cpp:751-827) whatever the camera's rate, and their NMPC iterates at
30 Hz (S_UAV_simple_acados.py:567-641). A replay has one row per frame, so each rate becomes
ticks on a grid anchored at the first frame's stamp, ``t0 + k * round(1e9 / rate)`` ns, and
each frame asks how many ticks fell since the previous frame, in ``(t_prev, t]``.

Servo (``ServoHold``): the node computes a command in the callback of every synchronised frame
(l.136-677) and a tick publishes the newest one computed before it (``ros::spinOnce`` runs the
callbacks of frames already received, l.755, then l.820 publishes). A frame stamped at ``t``
is taken as received at ``t`` and its command as ready just after, so a tick at ``tau``
publishes the newest frame stamped strictly before ``tau``. What a frame's row carries (the
command the NMPC reads) is the last publication at or before its stamp: after at least one
tick in ``(t_prev, t]`` it is the previous frame's command; with none, the one held before.
Before any publication it is zero (the node's reset state, l.103-114).
"""

from __future__ import annotations

from typing import Generic, TypeVar

T = TypeVar("T")


class Ticker:
    """Ticks of a fixed rate on a grid anchored at the first stamp it is given."""

    def __init__(self, rate_hz: float) -> None:
        if not rate_hz > 0.0:
            raise ValueError(f"Ticker: rate must be > 0, got {rate_hz}")
        self.period_ns = max(round(1e9 / rate_hz), 1)
        self._t0: int | None = None
        self._last: int | None = None

    def ticks(self, t_ns: int) -> int:
        """How many ticks fell in ``(previous stamp, t_ns]`` (the first call: the tick at ``t_ns``).

        A stamp going backwards gives none and does not move the clock back.
        """
        if self._t0 is None or self._last is None:
            self._t0 = self._last = t_ns
            return 1
        if t_ns <= self._last:
            return 0
        before = (self._last - self._t0) // self.period_ns
        now = (t_ns - self._t0) // self.period_ns
        self._last = t_ns
        return int(now - before)


class ServoHold(Generic[T]):
    """The servo command in effect at each frame when the servo publishes at ``rate_hz`` (module doc)."""

    def __init__(self, rate_hz: float, initial: T) -> None:
        self._ticker = Ticker(rate_hz)
        self._held = initial
        self._pending: T | None = None  # the newest frame's command, not yet published
        self._first = True

    def step(self, t_ns: int, computed: T | None) -> T:
        """The command in effect at this frame; ``computed``: this frame's (None: no callback ran)."""
        n = self._ticker.ticks(t_ns)
        if self._first:  # the tick at the first stamp: nothing was computed before it
            self._first = False
        elif n > 0 and self._pending is not None:
            self._held = self._pending
        if computed is not None:
            self._pending = computed
        return self._held


__all__ = ["ServoHold", "Ticker"]
