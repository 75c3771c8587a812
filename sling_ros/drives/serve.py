"""The emulator as a process (`sling emulate`): the rig's emulated drives on a
virtual CAN channel, served to other processes by python-can-remote bound to
127.0.0.1 only (the port of the rig's ws://127.0.0.1:<port>/ channel); for a rig on
ros2_control, stand-ins for its controllers on the ROS domain of the environment.

It prints one JSON line when the bridge listens ({"ready": ...}), then the plant's
own state every `report_period` ({"state": ...}), so a test or an operator sees
what the rig does whatever the driver says. Faults are injected on its standard
input, one per line: `fault hub [code]`, `freeze hub|winch|tether_angle`,
`silence`, `bus warning|passive|off|restarted` (an error frame of the host's CAN
controller, as socketcan delivers it)."""
from __future__ import annotations

import json
import os
import select
import sys
import threading

from can_remote.server import RemoteServer

from ..core.config import Mission
from ..scheduling import realtime
from .drive import BUS_FAULTS
from .emulator import ENCODERS, EmulatedPlant, emulator_for
from .rig import ROS2_CONTROL, Rig, remote_port

HOST = "127.0.0.1"  # never another address: the bus stays on this machine


def _inject(emulator: EmulatedPlant, line: str) -> str:
    words = line.split()
    if not words:
        return ""
    try:
        if words[0] == "fault" and len(words) in (2, 3):
            emulator.fault(words[1], int(words[2], 0) if len(words) == 3 else None)
        elif words[0] == "freeze" and len(words) == 2 and words[1] in ENCODERS:
            emulator.freeze(words[1])
        elif words == ["silence"]:
            emulator.silence()
        elif words[0] == "bus" and len(words) == 2 and words[1] in BUS_FAULTS:
            emulator.bus_error(words[1])
        else:
            return f"unknown fault {line.strip()!r}: fault hub|winch [code], freeze " \
                   f"{'|'.join(ENCODERS)}, silence, bus {'|'.join(BUS_FAULTS)}"
    except (KeyError, ValueError) as exc:
        return f"{line.strip()!r}: {exc}"
    return ""


def serve(rig: Rig, mission: Mission, report_period: float = 0.1, out=sys.stdout,
          commands=sys.stdin, stop: threading.Event | None = None, priority: int = 0) -> None:
    """Run the emulated rig (and its CAN bridge) until `stop` is set (or SIGINT),
    its threads under SCHED_FIFO at `priority` if not 0: drives and physics do not
    share the host's CPU, so the emulator should not be starved by the host's load."""
    refused = realtime(priority) if priority else None
    closing = []
    if rig.backend == ROS2_CONTROL:
        from ..ros.ros2_control_emulator import EmulatedRos2ControlRig
        emulator = EmulatedRos2ControlRig(rig, mission)
        ready = {"backend": rig.backend, "domain": os.environ.get("ROS_DOMAIN_ID", "0")}
    else:
        port = remote_port(rig.bus["channel"])
        channel = f"sling-emulator-{port}"
        emulator = emulator_for(rig, mission, channel=channel)
        server = RemoteServer(host=HOST, port=port, interface="virtual", channel=channel,
                              receive_own_messages=False)
        threading.Thread(target=server.serve_forever, name="can-bridge", daemon=True).start()
        closing = [server.shutdown, server.server_close]
        ready = {"host": HOST, "port": port, "backend": rig.backend}
    stop = stop or threading.Event()

    def say(**what):
        out.write(json.dumps(what) + "\n")
        out.flush()

    say(ready=ready, scheduling=refused or (f"SCHED_FIFO priority {priority}" if priority
                                            else "the default scheduler"))
    try:
        while not stop.is_set():
            if commands is None:
                stop.wait(report_period)
            elif select.select([commands], [], [], report_period)[0]:
                line = commands.readline()
                if not line:  # end of input: no more faults
                    commands = None
                else:
                    problem = _inject(emulator, line)
                    say(**({"error": problem} if problem else {"injected": line.strip()}))
            say(state=emulator.true_state())
    except KeyboardInterrupt:
        pass
    finally:
        for close in closing:
            close()
        emulator.close()
