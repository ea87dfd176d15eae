"""One line naming the machine a benchmark ran on: its figures move with the CPU (llvmpipe and
OpenCV use AVX-512 where there is one), so a figure is read beside the line it came with."""

from __future__ import annotations

import os
import platform
from pathlib import Path


def describe() -> str:
    """CPU model, core count and widest vector extension, e.g. 'AMD EPYC, 2 cores, AVX2'."""
    model, flags = platform.processor() or platform.machine(), set()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name":
                model = value.strip()
            elif key.strip() == "flags":
                flags = set(value.split())
            if model and flags:
                break
    vector = next((name.upper() for name in ("avx512f", "avx2", "avx", "sse4_2") if name in flags), "")
    vector = vector.replace("AVX512F", "AVX-512").replace("SSE4_2", "SSE4.2")
    return ", ".join(part for part in (model, f"{os.cpu_count()} cores", vector) if part)
