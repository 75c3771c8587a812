"""sling_ros.scheduling, in processes of its own (a test must not put pytest's
threads under SCHED_FIFO): every thread moved, or none and the reason."""
from __future__ import annotations

import ctypes
import os
import resource
import subprocess
import sys

import pytest

# threads of its own first (as a node's DDS threads are), then the policies of all
CHILD = """
import os, threading
from sling_ros.scheduling import realtime
started = threading.Event()
for _ in range(3):
    threading.Thread(target=started.wait, daemon=True).start()
print(realtime(50))
print(sorted({(os.sched_getscheduler(int(t)), os.sched_getparam(int(t)).sched_priority)
              for t in os.listdir("/proc/self/task")}))
started.set()
"""


def run_child(**kwargs) -> list[str]:
    out = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True,
                         timeout=60, **kwargs)
    assert out.returncode == 0, out.stderr
    return out.stdout.splitlines()


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="no SCHED_FIFO here")
def test_every_thread_of_the_process_goes_under_sched_fifo():
    refused, policies = run_child()
    if refused != "None":
        pytest.skip(f"this host refuses SCHED_FIFO to the tests' user: {refused}")
    assert policies == str([(os.SCHED_FIFO, 50)])


def without_the_right() -> None:
    """In the child, before exec: no rtprio limit, and CAP_SYS_NICE gone from the
    bounding set, so root's exec does not regain it (a user who may not drop it
    does not have it)."""
    PR_CAPBSET_DROP, CAP_SYS_NICE = 24, 23
    resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
    ctypes.CDLL(None).prctl(PR_CAPBSET_DROP, CAP_SYS_NICE)


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="no SCHED_FIFO here")
def test_a_process_without_the_right_is_refused_and_nothing_changes():
    refused, policies = run_child(preexec_fn=without_the_right)
    assert refused.startswith("SCHED_FIFO priority 50 refused: ") and "ermi" in refused
    assert policies == str([(os.SCHED_OTHER, 0)])
