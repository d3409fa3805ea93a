"""Process-level settings for the command-line tools (never applied on import).

glibc's malloc returns large freed blocks to the operating system and faults fresh pages
in on the next allocation. PyTorch's CPU kernels allocate megabyte-sized temporaries on
every call, so with the default settings the BA runs up to 2× slower on the CPU. The CLI
raises glibc's trim and mmap thresholds once at start-up; libraries are left alone.

On CUDA, the tools run under ``torch.use_deterministic_algorithms(True)``, so that the same
input gives the same trajectory there too (:func:`deterministic_cuda`).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

import torch

from salientvo.nn.determinism import CUBLAS_WORKSPACE

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
#: bytes of freed memory malloc keeps before returning it to the system
MALLOC_RETAIN_BYTES = 1 << 30


def tune_allocator() -> bool:
    """Apply the malloc settings above on Linux with glibc; return whether they were applied."""
    if not sys.platform.startswith("linux"):
        return False
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    ok_trim = mallopt(_M_TRIM_THRESHOLD, MALLOC_RETAIN_BYTES) == 1
    ok_mmap = mallopt(_M_MMAP_THRESHOLD, MALLOC_RETAIN_BYTES // 32) == 1
    return ok_trim and ok_mmap


def deterministic_cuda(device: str) -> bool:
    """On a CUDA device: deterministic algorithms for the rest of the process (and cuBLAS's
    workspace setting, unless the environment sets one). Return whether they were applied."""
    if not device.startswith("cuda"):
        return False
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", CUBLAS_WORKSPACE)
    torch.use_deterministic_algorithms(True)
    return True
