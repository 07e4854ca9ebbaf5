"""The Jazzy ``main()`` shape shared by every chem_apc node."""

from __future__ import annotations

import sys
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from chem_apc.errors import ConfigError

EXIT_CONFIG_ERROR = 2


def run_node(factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Init, build the node, spin until it is finished or shut down, clean up.

    A node may set ``self.finished = True`` to end with exit code 0 (the plant at the end
    of its run); ``self.exit_code`` overrides the code. A configuration error is logged
    and gives exit code 2. SIGINT and SIGTERM end with exit code 0.
    """
    rclpy.init(args=args if args is not None else sys.argv)
    node = None
    code = 0
    try:
        node = factory()
        while rclpy.ok() and not getattr(node, "finished", False):
            rclpy.spin_once(node, timeout_sec=0.1)
        code = int(getattr(node, "exit_code", 0))
    except ConfigError as exc:
        print(f"[FATAL] configuration error: {exc}", file=sys.stderr, flush=True)
        code = EXIT_CONFIG_ERROR
    except (KeyboardInterrupt, ExternalShutdownException):
        code = int(getattr(node, "exit_code", 0)) if node is not None else 0
    except RuntimeError:
        # A signal can shut the context down between rclpy.ok() and the executor's wait
        # (RCLError: "the given context is not valid"): that is a clean shutdown too.
        if rclpy.ok():
            raise
        code = int(getattr(node, "exit_code", 0)) if node is not None else 0
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code
