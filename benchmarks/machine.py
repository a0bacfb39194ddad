"""What every benchmark prints about the machine it ran on."""

from __future__ import annotations

import os
import platform
from pathlib import Path

import numpy as np


def cpu_name() -> str:
    """CPU model from /proc/cpuinfo (Linux), else the platform's machine name."""
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.machine()


def describe() -> str:
    """One line: CPU, cores, Python and numpy versions."""
    return (
        f"machine: {cpu_name()}, {os.cpu_count()} cores, Python {platform.python_version()},"
        f" numpy {np.__version__}"
    )
