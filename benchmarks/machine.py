"""One line naming the machine a benchmark ran on: its figures move with the CPU (llvmpipe and
OpenCV use AVX-512 where there is one), so a figure is read beside the line it came with."""

from __future__ import annotations

import os
import platform
import time
from functools import cache
from pathlib import Path

import cv2
import numpy as np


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


@cache
def _reference_image() -> np.ndarray:
    """A fixed 1200x900 grey image: scikit-image's gravel, tiled and cropped."""
    from skimage.data import gravel

    return np.ascontiguousarray(np.tile(gravel(), (2, 2))[:900, :1200])


def reference_ms() -> float:
    """Milliseconds of one fixed single-threaded job (ORB-2000 on a 1200x900 image), the same on
    every machine: timed beside a benchmark's own work, it tells how fast the machine ran then
    (a shared virtual machine's speed changes by up to 2-3x within minutes)."""
    image = _reference_image()
    orb = cv2.ORB_create(nfeatures=2000)
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        t0 = time.perf_counter()
        orb.detectAndCompute(image, None)
        return 1000 * (time.perf_counter() - t0)
    finally:
        cv2.setNumThreads(threads)
