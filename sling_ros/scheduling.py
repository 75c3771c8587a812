"""A process's threads under the realtime scheduler (SCHED_FIFO): what keeps the
loop's nodes on time while other processes load the host (nodes.REALTIME_PRIORITY).
No rclpy here: the drive emulator uses it too."""
from __future__ import annotations

import os


def realtime(priority: int) -> str | None:
    """Put every thread of this process under SCHED_FIFO at `priority` (threads
    started later inherit it). None if done, else why not (nothing changed)."""
    if not hasattr(os, "sched_setscheduler") or not os.path.isdir("/proc/self/task"):
        return "SCHED_FIFO is not available on this system"
    param = os.sched_param(priority)
    for tid in sorted(int(t) for t in os.listdir("/proc/self/task")):
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, param)
        except ProcessLookupError:  # the thread ended meanwhile
            continue
        except OSError as exc:  # EPERM: neither CAP_SYS_NICE nor an RLIMIT_RTPRIO this high
            default = os.sched_param(0)
            for done in os.listdir("/proc/self/task"):
                try:
                    os.sched_setscheduler(int(done), os.SCHED_OTHER, default)
                except OSError:
                    pass
            return f"SCHED_FIFO priority {priority} refused: {exc.strerror}"
    return None
