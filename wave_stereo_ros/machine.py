"""Name the machine a benchmark ran on, so that every timing it prints says where (stdlib only)."""

import os
from pathlib import Path


def cpu_name() -> str:
    """Return the CPU model (from /proc/cpuinfo on Linux) and the cores this process may use."""
    model = 'unknown CPU'
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                model = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    return f'{model}, {len(os.sched_getaffinity(0))} cores'
