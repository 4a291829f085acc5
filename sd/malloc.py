"""Keep freed memory in the process instead of handing it back to the OS (glibc only).

glibc serves allocations above its mmap threshold (at most 32 MiB) with a fresh `mmap` and
returns them with `munmap` on free, so every large tensor of an update (activations of
16 x 64 frames are tens of MiB) is page-faulted and zeroed by the kernel again on every
update. On the 2-core dev VM a fresh 50 MB tensor costs ~27 ms of page faults on top of the
op itself: `x * y` on 12.6M floats took 44 ms vs 16 ms with the settings below (measured
with `torch.set_num_threads(1)`). Turning mmap off and never trimming the heap makes freed
blocks reusable, as a caching allocator would; peak RSS is then kept for the process's life.

`tune()` is called by the entry points (sd.runtime.configure_process); set SD_MALLOC_TUNE=0
to leave glibc's defaults.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os

M_TRIM_THRESHOLD = -1   # mallopt parameter numbers from <malloc.h>
M_MMAP_MAX = -4
_NEVER_TRIM = 2 ** 31 - 1   # mallopt takes an int: ~2 GiB of free heap top before trimming


def tune() -> bool:
    """Apply the settings; True if glibc accepted them (False elsewhere, e.g. musl, macOS)."""
    if os.environ.get("SD_MALLOC_TUNE", "1") == "0":
        return False
    name = ctypes.util.find_library("c")
    if not name or not os.uname().sysname == "Linux":
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(M_MMAP_MAX, 0)) and bool(mallopt(M_TRIM_THRESHOLD, _NEVER_TRIM))
