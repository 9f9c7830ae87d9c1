"""What ONBOARD_COMPUTER_STATUS reports about this machine, read from /proc and /sys.

Linux only; anything that cannot be read is reported as MAVLink's "unused" value (UINT8_MAX
for loads, INT8_MAX for temperatures, UINT32_MAX for sizes), never as a guess.
"""

from __future__ import annotations

import glob
import os
from dataclasses import dataclass, field

UINT8_UNUSED = 255
INT8_UNUSED = 127
UINT32_UNUSED = 0xFFFFFFFF
MAX_CORES = 8  # cpu_cores[8] in ONBOARD_COMPUTER_STATUS


@dataclass
class HostStatus:
    """One reading; loads in percent (0-100), temperatures in °C, sizes in MiB."""

    uptime_ms: int = 0
    cpu_cores_pct: list[int] = field(default_factory=list)
    cpu_combined_pct: int = UINT8_UNUSED
    temperature_board_c: int = INT8_UNUSED
    temperature_cores_c: list[int] = field(default_factory=list)
    ram_used_mib: int = UINT32_UNUSED
    ram_total_mib: int = UINT32_UNUSED
    storage_used_mib: int = UINT32_UNUSED
    storage_total_mib: int = UINT32_UNUSED


def _read_cpu_times() -> list[tuple[int, int]]:
    """(busy, total) jiffies: the aggregate line first, then one per core."""
    out = []
    try:
        with open("/proc/stat") as f:
            for line in f:
                if not line.startswith("cpu"):
                    break
                vals = [int(v) for v in line.split()[1:]]
                idle = vals[3] + (vals[4] if len(vals) > 4 else 0)  # idle + iowait
                total = sum(vals[:8])  # guest time is already inside user/nice
                out.append((total - idle, total))
    except (OSError, ValueError, IndexError):
        return []
    return out


class HostMonitor:
    """Keeps the previous /proc/stat reading so loads are over the time between reads."""

    def __init__(self, storage_path: str = ".") -> None:
        self._storage_path = storage_path
        self._prev = _read_cpu_times()
        self._combined_history: list[int] = []

    def read(self) -> HostStatus:
        st = HostStatus()
        try:
            with open("/proc/uptime") as f:
                st.uptime_ms = int(float(f.read().split()[0]) * 1000)
        except (OSError, ValueError, IndexError):
            pass
        now = _read_cpu_times()
        if now and len(now) == len(self._prev):
            loads = []
            for (b1, t1), (b0, t0) in zip(now, self._prev, strict=True):
                dt = t1 - t0
                loads.append(min(100, round(100 * (b1 - b0) / dt)) if dt > 0 else UINT8_UNUSED)
            st.cpu_combined_pct = loads[0]
            st.cpu_cores_pct = loads[1:1 + MAX_CORES]
        self._prev = now
        st.ram_total_mib, st.ram_used_mib = _meminfo()
        temps = _thermal_zones_c()
        if temps:
            st.temperature_board_c = temps[0]
            st.temperature_cores_c = temps[1:1 + MAX_CORES]
        try:
            vfs = os.statvfs(self._storage_path)
            st.storage_total_mib = vfs.f_blocks * vfs.f_frsize >> 20
            st.storage_used_mib = (vfs.f_blocks - vfs.f_bfree) * vfs.f_frsize >> 20
        except OSError:
            pass
        return st


def _meminfo() -> tuple[int, int]:
    try:
        kv = {}
        with open("/proc/meminfo") as f:
            for line in f:
                name, _, rest = line.partition(":")
                kv[name] = int(rest.split()[0])  # kB
        total = kv["MemTotal"]
        return total >> 10, (total - kv["MemAvailable"]) >> 10
    except (OSError, KeyError, ValueError, IndexError):
        return UINT32_UNUSED, UINT32_UNUSED


def _thermal_zones_c() -> list[int]:
    temps = []
    for path in sorted(glob.glob("/sys/class/thermal/thermal_zone*/temp")):
        try:
            with open(path) as f:
                temps.append(max(-128, min(126, round(int(f.read()) / 1000))))
        except (OSError, ValueError):
            continue
    return temps
