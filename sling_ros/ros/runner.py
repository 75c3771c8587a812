"""One `main()` for every node, with the Jazzy shutdown idiom: SIGINT raises
KeyboardInterrupt, SIGTERM ExternalShutdownException; both end the node cleanly."""
from __future__ import annotations

import faulthandler
import signal
import sys
import time
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from ..core.errors import SlingError

EXIT_BAD_CONFIG = 2
STOP_SETTLE = 0.5  # s for a signal that cut an rclpy call short to show itself
DUMP_STACKS = signal.SIGUSR1  # `sling run` sends it to a node that ignored SIGINT, then kills it


def run_node(make: Callable[[], Node], args: list[str] | None = None) -> int:
    faulthandler.register(DUMP_STACKS, all_threads=True)  # every thread's stack to stderr
    rclpy.init(args=args)
    node = None
    try:
        node = make()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except SlingError as exc:  # configuration rejected at start-up
        name = node.get_name() if node else (sys.argv[0].rsplit("/", 1)[-1])
        print(f"{name}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_CONFIG
    except Exception:
        if not _signal_stopping():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _signal_stopping() -> bool:
    """Whether a SIGINT or SIGTERM is ending the node. A take or publish that a signal
    cuts short raises a plain error (rclpy's pybind11 layer: "Unable to convert call
    argument"), before the signal's KeyboardInterrupt or context shutdown shows."""
    deadline = time.monotonic() + STOP_SETTLE
    try:
        while rclpy.ok():
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)
    except KeyboardInterrupt:
        pass
    return True
