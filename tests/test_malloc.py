"""sd.malloc: with the tuning (on when `sd` is imported), the outputs of large tensor ops
reuse freed heap memory instead of being page-faulted in afresh from a new mmap every time;
SD_MALLOC_TUNE=0 leaves glibc's defaults."""
import os
import subprocess
import sys

import pytest

N = 12 * 2 ** 20          # 48 MiB of float32: above glibc's largest mmap threshold (32 MiB)
PROBE = f"""
import resource
import sd, torch
torch.set_num_threads(1)
faults = lambda: resource.getrusage(resource.RUSAGE_SELF).ru_minflt
x, y = torch.randn({N}), torch.randn({N})
for _ in range(2):
    z = x * y; w = z + x; del z, w
before = faults()
for _ in range(10):
    z = x * y; w = z + x; del z, w      # 20 fresh 48 MiB outputs
print(faults() - before)
"""


def page_faults(tune: str) -> int:
    env = {**os.environ, "SD_MALLOC_TUNE": tune}
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True,
                         text=True, timeout=120, check=True)
    return int(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc mallopt")
def test_large_outputs_reuse_freed_memory():
    pages = 20 * N * 4 // 4096
    untuned, tuned = page_faults("0"), page_faults("1")
    assert untuned > 0.9 * pages                     # glibc: mmap + munmap for every output
    assert tuned < 0.5 * pages                       # tuned: mostly freed heap blocks again
