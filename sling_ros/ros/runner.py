"""One `main()` for every node, with the Jazzy shutdown idiom: SIGINT raises
KeyboardInterrupt, SIGTERM ExternalShutdownException; both end the node cleanly."""
from __future__ import annotations

import faulthandler
import signal
import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from ..core.errors import SlingError

EXIT_BAD_CONFIG = 2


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
        if rclpy.ok():
            raise
        # a signal shut the context down while a callback was publishing: a clean stop
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
