"""What machine a measurement ran on, in the words its figures are reported in.

Timings here are ratios measured side by side, and they still differ from core to core:
the classifiers' training is native code whose speed depends on the vector units, so its
share of an iteration, and every ratio that contains it, moves with the machine. On the
machines this project runs on, the model name alone ("AMD EPYC") does not tell a Zen 3
from a Zen 5, so the processor is named by its model name, CPU family and model, and the
cores the process may use.
"""

from __future__ import annotations

import os
import platform
from pathlib import Path

__all__ = ["cpu_fields", "cpu_name", "has_avx512"]

_CPUINFO = Path("/proc/cpuinfo")


def cpu_fields(text: str | None = None) -> dict[str, str]:
    """The first processor's fields of ``/proc/cpuinfo`` (or of ``text``), by name; empty
    where there is no such file (macOS, Windows)."""
    if text is None:
        try:
            text = _CPUINFO.read_text(encoding="utf-8", errors="replace")
        except OSError:
            return {}
    fields: dict[str, str] = {}
    for line in text.splitlines():
        if not line.strip():
            if fields:
                break  # the first processor's block ends
            continue
        name, sep, value = line.partition(":")
        if sep:
            fields.setdefault(name.strip(), value.strip())
    return fields


def cpu_name(text: str | None = None, cores: int | None = None) -> str:
    """The processor, as figures name it: ``AMD EPYC, CPU family 25, model 1, 2 cores``
    (the model name alone where the family is not reported, the platform's name where
    there is no ``/proc/cpuinfo``)."""
    fields = cpu_fields(text)
    name = fields.get("model name") or platform.processor() or platform.machine() or "unknown"
    parts = [name]
    if "cpu family" in fields:
        parts.append(f"CPU family {fields['cpu family']}")
        if "model" in fields:
            parts.append(f"model {fields['model']}")
    count = cores if cores is not None else _usable_cores()
    if count:
        parts.append(f"{count} core{'s' if count != 1 else ''}")
    return ", ".join(parts)


def has_avx512(text: str | None = None) -> bool:
    """Whether the processor has AVX-512 (the ``avx512f`` flag)."""
    return "avx512f" in cpu_fields(text).get("flags", "").split()


def _usable_cores() -> int | None:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count()
