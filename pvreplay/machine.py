"""What this process may use of the machine (shared by the readers, the extractor, the plots and the pool)."""

from __future__ import annotations

import os


def usable_cpus() -> int:
    """The cores this process may run on (its affinity where the platform has one), at least 1."""
    if hasattr(os, "sched_getaffinity"):
        return max(len(os.sched_getaffinity(0)), 1)
    return os.cpu_count() or 1
