"""The vehicle-side chain ahead of the rest of the machine, or squeezed onto fewer cores (settings
`scheduling`). Each role applies them to itself at start, whoever started it (the launcher, a
shell, systemd, compose): Linux keeps nice, policy and affinity per thread and a new thread
inherits its creator's, so every thread there is gets them here and every later one inherits them.
A setting the process may not take is refused with one line (Refused), never taken in part.

A systemd unit that already applied the same values (Nice=, CPUSchedulingPolicy=) leaves nothing to
change here, so an unprivileged unit user passes; a value that differs needs the privilege.
"""
from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

CGROUP_CPU = Path("/sys/fs/cgroup/cpu")
POLICIES = {"other": os.SCHED_OTHER, "rr": os.SCHED_RR, "fifo": os.SCHED_FIFO}
PRIVILEGE = "needs root or CAP_SYS_NICE"


class Refused(Exception):
    """A scheduling setting this process cannot take: one line naming the setting and what to do."""


@dataclasses.dataclass(frozen=True)
class Plan:
    nice: int | None  # None: as started
    policy: str | None
    rt_priority: int
    cores: tuple[int, ...] | None  # None: every core allowed
    quota: float | None  # cores' worth of CPU time over `cores` (a cgroup), when cpus is a fraction
    group: str | None


def plan(sched: dict, role: str, vehicle: str, allowed: set[int]) -> Plan | None:
    """What `role` is to change about itself (None: nothing, it is no role), given the cores it may run on."""
    if role not in sched["roles"]:
        return None
    cpus = sched["cpus"]
    cores = quota = group = None
    if cpus:
        n = math.ceil(cpus)
        if n > len(allowed):
            raise Refused(f"scheduling.cpus {cpus:g}: more than the {len(allowed)} cores this process may use "
                          f"({','.join(map(str, sorted(allowed)))}); set at most {len(allowed)}, or 0 for all")
        cores = tuple(sorted(allowed)[:n])
        if cpus != n:
            quota, group = cpus, sched.get("cpu_group") or f"skyservo-{vehicle}"
    policy = sched["policy"] if sched["policy"] != "other" else None
    return Plan(sched["nice"] or None, policy, sched["rt_priority"], cores, quota, group)


def quota_us(cpus: float, period_us: int) -> int:
    """cpu.cfs_quota_us for `cpus` cores' worth of time per period (the kernel takes at least 1000)."""
    return max(1000, round(cpus * period_us))


def rt_runtime_us(cpus: float, cores: int, rt_period_us: int) -> int:
    """cpu.rt_runtime_us of a group whose real-time threads may use `cpus` of its `cores`: the kernel
    counts real-time time per core, and a group without any refuses real-time threads."""
    return round(rt_period_us * cpus / cores)


def describe(p: Plan) -> str:
    parts = [f"nice {p.nice}" if p.nice is not None else "", f"{p.policy} {p.rt_priority}" if p.policy else "",
             f"cores {','.join(map(str, p.cores))}" if p.cores is not None else "",
             f"quota {p.quota:g} core in cgroup {p.group}" if p.quota is not None else ""]
    return ", ".join(x for x in parts if x) or "as started"


def apply(cfg: dict, role: str) -> str | None:
    """Apply cfg["scheduling"] to this process if it is one of its roles; what it did, for the log."""
    p = plan(cfg["scheduling"], role, cfg["vehicle"], os.sched_getaffinity(0))
    if p is None:
        return None
    if p.quota is not None and p.group is not None and p.cores is not None:
        join_group(p.group, p.quota, len(p.cores), p.policy is not None)
    threads = [int(t) for t in os.listdir("/proc/self/task")]
    for tid in threads:
        if p.cores is not None:
            os.sched_setaffinity(tid, p.cores)
        if p.nice is not None and os.getpriority(os.PRIO_PROCESS, tid) != p.nice:
            try:
                os.setpriority(os.PRIO_PROCESS, tid, p.nice)
            except PermissionError:
                raise Refused(f"scheduling.nice {p.nice}: not permitted ({PRIVILEGE}; a systemd unit: "
                              f"Nice={p.nice}); run it so, or set scheduling.nice: 0") from None
        if p.policy is not None:
            want = POLICIES[p.policy]
            if (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority) != (want, p.rt_priority):
                try:
                    os.sched_setscheduler(tid, want, os.sched_param(p.rt_priority))
                except PermissionError:
                    raise Refused(f"scheduling.policy {p.policy} at rt_priority {p.rt_priority}: not permitted "
                                  f"({PRIVILEGE}, and a cgroup that grants real-time time; a systemd unit: "
                                  f"CPUSchedulingPolicy={p.policy} CPUSchedulingPriority={p.rt_priority}); run "
                                  "it so, or set scheduling.policy: other") from None
    return describe(p)


def join_group(name: str, cpus: float, cores: int, realtime: bool) -> None:
    """Move this process into the cgroup v1 cpu group `name` (made if missing) limited to `cpus` cores."""
    d = CGROUP_CPU / name
    try:
        d.mkdir(exist_ok=True)
        (d / "cpu.cfs_quota_us").write_text(str(quota_us(cpus, int((d / "cpu.cfs_period_us").read_text()))))
        rt = d / "cpu.rt_runtime_us"
        if realtime and rt.exists():  # the CFS quota does not bound real-time threads; this does
            rt.write_text(str(rt_runtime_us(cpus, cores, int((d / "cpu.rt_period_us").read_text()))))
        (d / "cgroup.procs").write_text(str(os.getpid()))
    except OSError as e:
        raise Refused(f"scheduling.cpus {cpus:g}: cannot set the CPU quota in cgroup {d} "
                      f"({e.strerror or e}); give a whole number of cores, or run as root with a cgroup v1 cpu "
                      "controller at /sys/fs/cgroup/cpu") from None


def remove_group(name: str) -> None:
    """Remove a group once its processes are gone (a launcher's own); one still in use stays."""
    try:
        (CGROUP_CPU / name).rmdir()
    except OSError:
        pass
