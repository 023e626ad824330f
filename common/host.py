"""What machine a measurement ran on, so that wall times carry their hardware.

The same 2-core class of machine has run the default league in 1,331 s on one day and 539 s on another
(docs/RESULTS.md), with bit-identical results; a wall time without its CPU cannot be compared. The
benchmarks' JSON and ``league.run``'s ``summary.json`` both record :func:`host`::

    summary["host"] = host()        # {"machine": "Linux x86_64, AMD EPYC", "cpu_count": 2, "python": "3.11.7"}
"""

from __future__ import annotations

import os
import platform
from pathlib import Path


def cpu_model(cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    """The first ``model name`` in ``cpuinfo`` (Linux), else what :mod:`platform` knows of the processor."""
    try:
        for line in cpuinfo.read_text().splitlines():
            key, sep, value = line.partition(":")
            if sep and key.strip() == "model name" and value.strip():
                return value.strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def host(cpuinfo: Path = Path("/proc/cpuinfo")) -> dict[str, object]:
    """The machine this process runs on: OS, architecture and CPU model, logical CPUs, Python version."""
    return {"machine": f"{platform.system()} {platform.machine()}, {cpu_model(cpuinfo)}",
            "cpu_count": os.cpu_count(), "python": platform.python_version()}


__all__ = ["cpu_model", "host"]
