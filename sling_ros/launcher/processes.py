"""Node processes: a locked ROS domain, the executables, their parameters, start
and stop by PID."""
from __future__ import annotations

import ctypes
import fcntl
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

from ..core.errors import SlingError
from ..core.vocabulary import loop_mode
from ..nodes import NODES, PACKAGE, REALTIME_PRIORITY, RECORDER, RECORDING, SIM, NodeSpec
from ..ros.runner import ACK_WAIT, DUMP_STACKS, EXIT_WAIT

DOMAIN_IDS = range(0, 102)  # the ROS_DOMAIN_IDs ROS 2 documents as safe on Linux
DOMAINS = range(20, 101)  # ROS_DOMAIN_IDs `sling run` picks from when none is given
STOP_GRACE = EXIT_WAIT + ACK_WAIT + 1.0  # s for a node to end on SIGINT before SIGKILL
STACK_DUMP_WAIT = 0.5  # s for a hung node to write its threads' stacks to its log

Procs = list[tuple[str, subprocess.Popen]]  # (executable, process)


class RunError(SlingError):
    """The graph cannot be started or run as asked."""


@contextmanager
def ros_domain(requested: int | None):
    """A ROS_DOMAIN_ID no other `sling run` on this machine holds (a lock per domain)."""
    candidates = [requested] if requested is not None else list(DOMAINS)
    for domain in candidates:
        path = Path(tempfile.gettempdir()) / f"sling-ros-domain-{domain}.lock"
        fh = open(path, "w")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            continue
        try:
            yield domain
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
            fh.close()
        return
    raise RunError(f"no free ROS domain among {candidates[0]}..{candidates[-1]} "
                   "(another `sling run` holds each)")


def executable(name: str) -> str:
    """The node executable: beside this interpreter (a venv), on PATH, or in an
    ament prefix's lib/sling_ros (a colcon install)."""
    here = Path(sys.executable).parent / name
    if here.exists():
        return str(here)
    found = shutil.which(name)
    if found:
        return found
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        candidate = Path(prefix) / "lib" / PACKAGE / name
        if prefix and candidate.exists():
            return str(candidate)
    raise RunError(f"executable {name!r} not found (install the package: pip install -e .)")


def node_environment(domain: int) -> dict[str, str]:
    """The environment of a node on `domain`, its discovery kept on this host."""
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                PYTHONUNBUFFERED="1")


def graph(mode: str, record: bool) -> tuple[NodeSpec, ...]:
    """The nodes a run in `mode` starts (the recorder only if recording)."""
    return tuple(spec for spec in NODES
                 if mode in spec.modes and (record or spec.role != RECORDING))


def graph_params(ms, mode: str, real_time_factor: float = 1.0, options: dict | None = None,
                 bag: Path | None = None, specs=NODES):
    """The parameters of the nodes in `specs`: the mission for all, and to each node
    those of `mode`, `real_time_factor` and `options` (None: its default) it declares.
    The recorder writes to `bag` (by default runs/<UTC time>), stamped on sim time
    when the simulator is the plant."""
    from ..ros.params import GraphParams, mission_parameters
    given = {"mode": loop_mode(mode), "real_time_factor": float(real_time_factor),
             **{k: v for k, v in (options or {}).items() if v is not None}}
    own = {spec.name: {p.name: given[p.name] for p in spec.params if p.name in given}
           for spec in specs}
    if RECORDER.name in own:
        own[RECORDER.name] = {"bag_path": str(bag or ""), "use_sim_time": mode in SIM.modes}
    return GraphParams(mission_parameters(ms), own)


def _end_with_parent() -> None:
    """In the child, before exec: SIGINT when `sling run` dies, even by SIGKILL, so no
    node is orphaned (a controller left running would go on commanding the drivers)."""
    PR_SET_PDEATHSIG = 1
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGINT)


def start_nodes(specs, params_path: Path, domain: int, log_dir: Path) -> Procs:
    """Start each node with the params file; its output goes to log_dir/<executable>.log."""
    procs = []
    env = node_environment(domain)
    for spec in specs:
        with open(log_dir / f"{spec.executable}.log", "w") as log:
            cmd = [executable(spec.executable), "--ros-args", "--params-file", str(params_path)]
            procs.append((spec.executable, subprocess.Popen(
                cmd, env=env, stdout=log, stderr=subprocess.STDOUT, preexec_fn=_end_with_parent)))
    return procs


EMULATOR = "sling_emulator"  # its log file and its name in node_exit_codes


def start_emulator(ms, rig_path: str, domain: int, log_dir: Path, timeout: float,
                   priority: int = REALTIME_PRIORITY.default) -> tuple[str, subprocess.Popen]:
    """`sling emulate` for the rig file (its drives on the mission's plant), once it is
    ready (its CAN bridge listening on 127.0.0.1, or its ros2_control stand-ins on
    `domain`); the plant's own states go to its log."""
    import yaml
    mission_path = log_dir / "emulated_mission.yaml"
    mission_path.write_text(yaml.safe_dump(ms.to_dict(), sort_keys=False))
    log_path = log_dir / f"{EMULATOR}.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen([executable("sling"), "emulate", "--config", str(mission_path),
                                 "--rig", str(rig_path), "--realtime-priority", str(priority)],
                                stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env=node_environment(domain),
                                preexec_fn=_end_with_parent)
    deadline = time.monotonic() + timeout
    while '"ready"' not in log_path.read_text(errors="replace"):
        if proc.poll() is not None or time.monotonic() > deadline:
            stop_nodes([(EMULATOR, proc)])
            raise RunError(f"the drive emulator did not start: "
                           f"{log_path.read_text(errors='replace')[-2000:]}")
        time.sleep(0.05)
    return EMULATOR, proc


def continue_nodes(procs: Procs) -> None:
    """SIGCONT every node still running: one someone stopped (SIGSTOP, a debugger's
    Ctrl-Z) runs again, to end on its own path when asked (a drive node leaving the
    drives held and disabled, the recorder taking what the others send and closing
    its bag) instead of being killed after the grace with its work undone. Sent after
    a node's SIGINT (stop_nodes), that SIGINT is pending as it resumes: a stopped
    controller is not first left running on the states it missed."""
    for _, p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGCONT)


def stop_nodes(procs: Procs) -> dict[str, int]:
    """SIGINT every node (continued, if stopped), then SIGKILL what has not ended
    within STOP_GRACE (after a stack dump to its log); return each one's exit code."""
    for _, p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    continue_nodes(procs)
    deadline = time.monotonic() + STOP_GRACE
    codes = {}
    for name, p in procs:
        try:
            codes[name] = p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:  # hung: have it print where, then kill it
            p.send_signal(DUMP_STACKS)
            time.sleep(STACK_DUMP_WAIT)
            p.kill()
            codes[name] = p.wait()
    return codes


def dead(procs: Procs) -> list[tuple[str, int]]:
    """(executable, exit code) of every node that has ended."""
    return [(n, p.returncode) for n, p in procs if p.poll() is not None]
