"""The memory budget: work that cannot fit is refused up front, in one line (exit 2).

The budget is ``$DYNLIGHT_MEMORY_GB`` (GiB) if set, else the memory the kernel says is available
(``MemAvailable`` in /proc/meminfo), else the free physical pages (``os.sysconf``); where none of
these is known there is no check. The bake, the encoder and the file reader estimate their peak
from their settings or from a file's headers and compare it with the budget before they start.
"""

from __future__ import annotations

import math
import os

from viewer.errors import UserError

MEMORY_ENV = "DYNLIGHT_MEMORY_GB"
GIB = 1 << 30


class MemoryBudgetError(UserError):
    """The work would not fit the memory budget (the input itself may be fine)."""


def memory_budget() -> int | None:
    """Bytes this process may use, or None where unknown."""
    env = os.environ.get(MEMORY_ENV)
    if env:
        try:
            gib = float(env)
        except ValueError:
            gib = math.nan
        if not (math.isfinite(gib) and gib > 0):
            raise UserError(f"{MEMORY_ENV} must be a positive number of GiB, got {env!r}")
        return int(gib * GIB)
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        return None


def format_bytes(n: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{n / 1e3:.1f} kB"


def check_memory(need: int, what: str, advice: str) -> None:
    """UserError if ``need`` bytes exceed the budget: '<what> needs about X of memory, ...; <advice>'."""
    budget = memory_budget()
    if budget is not None and need > budget:
        source = f"set by {MEMORY_ENV}" if os.environ.get(MEMORY_ENV) else f"available ({MEMORY_ENV} overrides)"
        raise MemoryBudgetError(f"{what} needs about {format_bytes(need)} of memory, more than the "
                        f"{format_bytes(budget)} {source}: {advice}")


# --- the process's memory now (the benchmark's table, the memory probe, the soak test) ---------------

def process_resident_bytes() -> int | None:
    """The resident set size of this process now, in bytes (Linux: /proc/self/statm); None where
    the platform does not tell (the peak of resource.getrusage is not the current size)."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return None


def peak_resident_bytes() -> int | None:
    """The highest resident set size of this process so far, in bytes (Linux: VmHWM); None where
    unknown."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def release_freed_heap() -> None:
    """Hand the C heap's free pages back to the system (glibc's malloc_trim; elsewhere nothing), so
    that what a big build frees in pieces leaves the resident set (the sunvis mode's visibility track:
    about 70 MB on thesis-room at 1024^2) and the resident size is what is still held."""
    import ctypes
    import ctypes.util

    try:
        ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass
