"""sd.malloc: with the tuning (applied by the entry points, sd.runtime.configure_process), large tensors are served from the
heap and their memory stays in the process for the next ones, instead of a fresh mmap
(page-faulted in) and munmap for every output; SD_MALLOC_TUNE=0 leaves glibc's defaults.

Tested on the mechanism, glibc's own allocator counters (mallinfo2: bytes in mmap'd blocks,
heap size, free heap bytes), not on page-fault counts, which depend on what else the
machine does (memory pressure, DAMON reclaiming idle pages) and miss thresholds by a page.
"""
import ctypes
import ctypes.util
import json
import os
import subprocess
import sys

import pytest

N = 12 * 2 ** 20          # 48 MiB of float32: above glibc's largest mmap threshold (32 MiB)
BYTES = 4 * N
PROBE = f"""
import ctypes, ctypes.util, json
from sd.runtime import configure_process
configure_process()
import torch
torch.set_num_threads(1)

class MallInfo2(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd",
                                              "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]
libc = ctypes.CDLL(ctypes.util.find_library("c"))
libc.mallinfo2.restype = MallInfo2

def info():
    m = libc.mallinfo2()
    return {{"heap": m.arena, "mmapped": m.hblkhd, "free": m.fordblks}}

x, y = torch.randn({N}), torch.randn({N})
out = {{"before": info()}}
z = x * y
out["alive"] = info()                    # one more 48 MiB tensor alive
del z
out["freed"] = info()
for _ in range(10):
    z = x * y; w = z + x; del z, w       # an update-like loop of large outputs
out["warm"] = info()
for _ in range(10):
    z = x * y; w = z + x; del z, w
out["steady"] = info()
print(json.dumps(out))
"""


def malloc_stats(tune: str) -> dict:
    env = {**os.environ, "SD_MALLOC_TUNE": tune}
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True,
                         text=True, timeout=300, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _has_mallinfo2() -> bool:
    name = ctypes.util.find_library("c")
    return bool(name) and hasattr(ctypes.CDLL(name), "mallinfo2")     # glibc >= 2.33


@pytest.mark.skipif(not sys.platform.startswith("linux") or not _has_mallinfo2(),
                    reason="glibc mallopt / mallinfo2")
def test_large_tensors_come_from_a_heap_that_keeps_freed_memory():
    untuned = malloc_stats("0")
    # glibc's defaults: the tensor is its own mmap'd block, unmapped (given back) when freed
    assert untuned["alive"]["mmapped"] - untuned["before"]["mmapped"] >= BYTES
    assert untuned["freed"]["mmapped"] == untuned["before"]["mmapped"]
    assert untuned["alive"]["heap"] - untuned["before"]["heap"] < BYTES // 2

    tuned = malloc_stats("1")
    # tuned: no mmap'd block at all; the heap grows to hold the tensor ...
    assert tuned["alive"]["mmapped"] == tuned["before"]["mmapped"]
    assert tuned["steady"]["mmapped"] == tuned["before"]["mmapped"]
    assert tuned["alive"]["heap"] - tuned["before"]["heap"] >= BYTES
    # ... keeps it when the tensor is freed (not trimmed back to the OS) ...
    assert tuned["freed"]["heap"] == tuned["alive"]["heap"]
    assert tuned["freed"]["free"] - tuned["alive"]["free"] >= BYTES
    # ... and, once warm, serves every new output from freed memory: the heap stops growing
    # (less than half a tensor over 20 more 48 MiB outputs)
    assert tuned["steady"]["heap"] - tuned["warm"]["heap"] < BYTES // 2
