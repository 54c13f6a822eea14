"""What host a benchmark ran on, and how fast it was at that moment.

This machine's speed varies about 2x within a day at the same load average, with no
steal time reported (README, "Speed"). A benchmark's absolute times therefore mean little
without a peer measured in the same run: :func:`speed_probe_ms` times two fixed
single-threaded numba kernels, one arithmetic (a division per step, as in the mapper's
per-voxel projection) and one of random reads over 64 MB (as its block look-ups), so that
two runs' times can be compared through their probes.
"""

from __future__ import annotations

import os
import platform
import time

import numpy as np
from numba import njit

#: CPU features that decide the fast paths of the libraries used here.
FLAGS_OF_INTEREST = ("avx2", "avx512f", "avx512_bf16", "amx_tile", "amx_bf16")


def host_info() -> dict:
    """CPU model, cores, clock, the features of :data:`FLAGS_OF_INTEREST` and the load."""
    info = {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version()}
    try:
        text = open("/proc/cpuinfo").read()
    except OSError:
        return info
    fields = {}
    for line in text.splitlines():
        if ":" in line:
            key, _, value = line.partition(":")
            fields.setdefault(key.strip(), value.strip())
    flags = set(fields.get("flags", "").split())
    info.update(cpu=fields.get("model name", "?"), mhz=float(fields.get("cpu MHz", "nan")),
                flags=[f for f in FLAGS_OF_INTEREST if f in flags])
    if hasattr(os, "getloadavg"):
        info["load"] = [round(v, 2) for v in os.getloadavg()]
    return info


@njit(cache=True, nogil=True)
def _arithmetic(a, rounds):
    s = 0.0
    for _ in range(rounds):
        for i in range(a.shape[0]):
            v = a[i] * 1.0000001 + 0.5
            a[i] = v - np.floor(v)  # bounded values
            s += 1.0 / (1.0 + a[i])
    return s


@njit(cache=True, nogil=True)
def _random_reads(table, index):
    s = 0.0
    for i in range(index.shape[0]):
        s += table[index[i]]
    return s


def probe_text(before: dict, after: dict) -> str:
    """``speed probe (ms, arithmetic / memory) A / M -> A / M`` for a benchmark's output."""
    return (f"speed probe (ms, arithmetic / memory) {before['arithmetic']} / {before['memory']} -> "
            f"{after['arithmetic']} / {after['memory']}")


def speed_probe_ms(repeats: int = 9) -> dict:
    """Median wall ms of the two fixed kernels: ``{"arithmetic": ms, "memory": ms}``
    (lower = a faster host right now)."""
    rng = np.random.default_rng(0)
    a = rng.random(1_000_000)
    table = rng.random(8_000_000).astype(np.float64)  # 64 MB: beyond the caches
    index = rng.integers(0, table.shape[0], 4_000_000)
    _arithmetic(a[:16].copy(), 1)  # compile (or load the cache) outside the timing
    _random_reads(table, index[:16])
    out = {}
    for name, run in (("arithmetic", lambda: _arithmetic(a, 16)), ("memory", lambda: _random_reads(table, index))):
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            run()
            times.append(time.perf_counter() - t0)
        out[name] = round(1000 * float(np.median(times)), 1)
    return out
