"""Facts about the machine this process runs on, for the layouts that depend on them.

The simulator picks its camera threads by how many CPUs it may use (arm/sim/arm.py),
and a sweep gives each local worker cores / workers of them (sweep/cluster.py): both
count them here, the same way. Nothing blocks.
"""

from __future__ import annotations

import os


def usable_cpus() -> int:
    """The CPUs the calling thread may run on (Linux: its affinity; elsewhere all)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1
