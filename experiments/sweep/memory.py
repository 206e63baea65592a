"""glibc's allocator told to keep the memory a sweep frees, instead of handing it back at once.

Every run allocates and frees the same few megabytes of NumPy temporaries (masked pixels, error
maps). By default glibc serves blocks above 128 KiB (its threshold rises only up to 32 MiB) with
``mmap`` and gives them back with ``munmap`` when freed, so each run faults its pages in afresh;
on the 2-core VMs this project is measured on that tripled the cost of the error statistics
(``error_metrics`` of a 512² image: 19 ms, 6 ms with memory kept; the whole quick sweep's
metrics 4.1 s -> 3.1 s). Kept, freed memory is reused by the next run; the top of the heap is given
back only beyond ``KEEP_BYTES`` (memory freed below a live block, or in another thread's arena, was
never given back by glibc anyway).
"""

from __future__ import annotations

import ctypes
import sys

#: ``mallopt`` parameters (glibc's malloc.h).
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3
#: Blocks up to this size come from the heap, and up to this much freed memory is kept.
KEEP_BYTES = 1 << 30
#: The heap grows by this much more than it needs at each extension.
TOP_PAD_BYTES = 64 << 20


def keep_freed_memory() -> bool:
    """Set glibc's thresholds (module docstring) for this process; False where it is not glibc."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):  # musl and others: their own allocator, left alone
        return False
    settings = ((_M_MMAP_THRESHOLD, KEEP_BYTES), (_M_TRIM_THRESHOLD, KEEP_BYTES), (_M_TOP_PAD, TOP_PAD_BYTES))
    return all([mallopt(option, value) == 1 for option, value in settings])  # each one tried
