"""The machine a measurement was made on: versions, cores and CPU model, recorded in every
metrics JSON (environment_info) and beside every measured step time (infra/stamps.py), since
times and host-compiled results compare only within one machine.
"""
import os
import platform
import sys

import numpy as np


def environment_info(threads=None):
    """Versions, thread count and machine, recorded in every metrics JSON."""
    info = {"python": platform.python_version(), "numpy": np.__version__,
            "machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.system()}",
            "cpu": _cpu_model()}
    for mod in ("mujoco", "cv2", "torch", "onnxruntime"):
        if mod in sys.modules:
            info[mod] = getattr(sys.modules[mod], "__version__", "?")
    if threads is not None:
        info["threads"] = int(threads)
    return info


def _cpu_model():
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"
