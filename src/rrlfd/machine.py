"""The machine a figure is measured on: its CPU model, cores and widest vector unit (Linux ``/proc/cpuinfo``).

Two CPUs of one model name can differ in their vector units (the project's "AMD EPYC" sessions have had AVX2
alone, and AVX-512 with BF16), and the unit decides BC's precision (``cpu_has_native_bf16``) and speed, so
every result row and run summary names it.
"""

from __future__ import annotations

import functools
import os
import platform
from pathlib import Path

CPUINFO = Path("/proc/cpuinfo")
VECTOR_UNITS = (
    ("amx_bf16", "AMX"),
    ("avx512_bf16", "AVX-512 BF16"),
    ("avx512f", "AVX-512"),
    ("avx2", "AVX2"),
)
"""A CPU flag and its name, the widest first."""
NATIVE_BF16_FLAGS = ("amx_bf16", "avx512_bf16")


def _cpuinfo() -> str:
    try:
        return CPUINFO.read_text()
    except OSError:
        return ""


def _first_cpu(cpuinfo: str) -> tuple[str | None, frozenset[str]]:
    """The model name and the flags of the first CPU listed."""
    model = None
    for line in cpuinfo.splitlines():
        if line.startswith("model name"):
            model = line.split(":", 1)[1].strip()
        elif line.startswith("flags"):
            return model, frozenset(line.split(":", 1)[1].split())
    return model, frozenset()


def describe_cpu(cpuinfo: str, fallback_model: str, cores: int) -> str:
    """``machine_name`` from the text of ``/proc/cpuinfo`` (its first CPU's model and flags)."""
    model, flags = _first_cpu(cpuinfo)
    unit = next((name for flag, name in VECTOR_UNITS if flag in flags), None)
    return f"{model or fallback_model}, {cores} cores" + (f", {unit}" if unit else "")


def usable_cores() -> int:
    """The cores this process may run on (its affinity where the OS has one, else the machine's count)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


@functools.cache
def machine_name() -> str:
    """The CPU model, the cores and the widest vector unit (``AMD EPYC, 2 cores, AVX-512 BF16``)."""
    return describe_cpu(_cpuinfo(), platform.processor() or platform.machine(), os.cpu_count() or 1)


@functools.cache
def cpu_has_native_bf16() -> bool:
    """Whether this CPU computes bf16 natively (AMX or AVX512-BF16).

    Without them ``torch.autocast("cpu", dtype=torch.bfloat16)`` emulates bf16 and runs several times slower
    than fp32, so the ``cpu`` preset turns bf16 on only where this returns True.
    """
    _, flags = _first_cpu(_cpuinfo())
    return any(flag in flags for flag in NATIVE_BF16_FLAGS)
