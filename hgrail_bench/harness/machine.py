"""What machine computed a result: the CPU model and the instruction sets that decide which
float kernels NumPy, OpenBLAS and torch pick at run time (recorded in manifests, submissions
and the verification ledger, so that a re-run on another CPU can be read as such)."""

from __future__ import annotations

import functools
import platform
from pathlib import Path

#: the instruction-set flags that change which SIMD kernels run (and so the last digits)
SIMD_FLAGS = (
    "sse4_2",
    "avx",
    "avx2",
    "fma",
    "avx512f",
    "avx512dq",
    "avx512bw",
    "avx512vl",
    "avx512_vnni",
    "avx512_bf16",
    "amx_tile",
    "asimd",
    "sve",
    "sve2",
)


def _cpuinfo() -> dict[str, str]:
    """The first processor's fields of ``/proc/cpuinfo`` (empty where there is none)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return {}
    fields: dict[str, str] = {}
    for line in text.splitlines():
        if not line.strip():
            if fields:
                break  # one processor is enough: they are alike
            continue
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    return fields


@functools.cache
def cpu_identity() -> dict[str, object]:
    """``{"machine", "model", "simd"}``: the architecture (``x86_64``, ``aarch64``), the CPU
    model name, and which of :data:`SIMD_FLAGS` it has, in that order; and ``family`` on x86
    (vendor, family, model and stepping numbers), because a virtual machine's model name can
    be the same for two CPU generations whose math libraries pick different kernels (torch's
    MKL does: ``docs/trust.md``)."""
    info = _cpuinfo()
    flags = set((info.get("flags") or info.get("Features") or "").split())
    model = info.get("model name") or info.get("Hardware") or platform.processor() or "unknown"
    found: dict[str, object] = {
        "machine": platform.machine(),
        "model": model,
        "simd": [flag for flag in SIMD_FLAGS if flag in flags],
    }
    numbers = [info.get(key) for key in ("vendor_id", "cpu family", "model", "stepping")]
    if all(numbers):
        vendor, family, number, stepping = numbers
        found["family"] = f"{vendor} family {family} model {number} stepping {stepping}"
    return found


def describe_cpu(cpu: object) -> str:
    """One short line for a recorded :func:`cpu_identity` (``unknown`` when not recorded)."""
    if not isinstance(cpu, dict):
        return "unknown CPU"
    simd = cpu.get("simd") or []
    widest = next((f for f in ("avx512f", "avx2", "avx", "sve2", "sve", "asimd") if f in simd), "")
    isa = f"{cpu.get('machine', '?')}, {widest}" if widest else str(cpu.get("machine", "?"))
    family = cpu.get("family")
    return f"{cpu.get('model', 'unknown')} ({isa}{f'; {family}' if family else ''})"
