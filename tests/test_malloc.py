"""The allocator settings of granular/_malloc.py: freed memory is reused, not faulted in again."""
import os
import subprocess
import sys
import textwrap

import pytest

from granular import _malloc

# A worker thread (as XLA's) allocates, touches and frees 64 MB; the resident memory of
# the process after the free says whether the pages were kept for the next request or
# handed back to the kernel (glibc's default for a block that large: munmap).
PROBE = textwrap.dedent("""
    import os, threading
    import numpy as np
    import granular, granular._malloc as m
    def resident():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    out = {}
    def work():
        before = resident()
        a = np.ones(8 * 2**20)  # 64 MiB, every page touched
        del a
        out["kept"] = resident() - before
    t = threading.Thread(target=work); t.start(); t.join()
    applied = m._applied
    if "RETURN" in os.environ:  # after return_freed_memory, glibc's defaults again
        m.return_freed_memory()
        t = threading.Thread(target=work); t.start(); t.join()
    print(applied, out["kept"])
""")
BLOCK = 64 * 2**20


def _probe(keep: str, give_back: bool = False):
    env = {**os.environ, _malloc.KEEP_MEMORY_ENV: keep}
    if give_back:
        env["RETURN"] = "1"
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, check=True)
    applied, kept = out.stdout.split()
    return applied == "True", int(kept)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt, /proc/self/statm")
def test_freed_memory_is_kept_and_the_opt_out_restores_the_default():
    applied, kept = _probe("1")
    if not applied:
        pytest.skip("the C library is not glibc")
    assert kept > 0.9 * BLOCK  # freed, but still the process's: the next block reuses it
    applied_off, kept_off = _probe("0")
    assert not applied_off
    assert kept_off < 0.1 * BLOCK  # glibc's default: unmapped at the free
    applied_back, kept_back = _probe("1", give_back=True)
    assert applied_back and kept_back < 0.1 * BLOCK  # return_freed_memory: the default again
