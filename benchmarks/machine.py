"""The machine a benchmark ran on, printed beside its absolute figures: on these shared hosts the CPU
model changes from machine to machine and its speed from hour to hour, so a figure means little
without it. Ratios measured within one run are what compare across machines."""

from __future__ import annotations

import os
import platform

# The vector extensions that decide the CNNs' speed (torch's int8 kernels want VNNI).
FLAGS = ("avx2", "avx512f", "avx512_vnni", "avx_vnni", "amx_int8")


def describe() -> str:
    model, flags = platform.processor() or platform.machine(), set()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                key = key.strip()
                if key == "model name":
                    model = value.strip()
                elif key == "flags":
                    flags = set(value.split())
                    break
    except OSError:
        pass
    have = [f for f in FLAGS if f in flags]
    return f"{model}, {os.cpu_count()} cores, {' '.join(have) if have else 'no AVX2'}"


if __name__ == "__main__":
    print(describe())
