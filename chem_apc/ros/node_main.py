"""The Jazzy ``main()`` shape shared by every chem_apc node."""

from __future__ import annotations

import os
import re
import sys
import time
from collections.abc import Callable

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from chem_apc.blas import limit_blas_threads
from chem_apc.config.yaml_names import check_params_files
from chem_apc.errors import ConfigError
from chem_apc.ros.executors import executor_name, make_executor
from chem_apc.ros.managed import TRACEBACK_ENV, ManagedNode, startup_reason

EXIT_CONFIG_ERROR = 2
SHUTDOWN_GRACE_S = 1.0
"""After an executor error, how long to wait for a signal's shutdown of the context [s]."""


def shutting_down(grace_s: float = SHUTDOWN_GRACE_S) -> bool:
    """Whether rclpy's default context is shut down or is being shut down: waits up to
    ``grace_s`` [s] for a signal's asynchronous shutdown to land (a SIGINT that arrives
    meanwhile counts as one)."""
    deadline = time.monotonic() + grace_s
    try:
        while rclpy.ok():
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)
    except KeyboardInterrupt:
        return True
    return True


def _fatal(text: str) -> int:
    print(f"[FATAL] {text}", file=sys.stderr, flush=True)
    return EXIT_CONFIG_ERROR


def _rcl_reason(exc: BaseException) -> str:
    """rcl's message without its C source locations (``, at /project/src/...``)."""
    return re.sub(r",? at /\S+:\d+", "", str(exc)).strip()


def _params_files(args: list[str] | None) -> list[str]:
    """The ``--params-file`` paths among the node's arguments (rcl's order)."""
    args = list(args if args is not None else sys.argv)
    return [b for a, b in zip(args, args[1:]) if a == "--params-file"]


def _with_files(text: str, files: list[str]) -> str:
    """``text`` naming the params file(s) it came from, unless it names them already."""
    missing = [f for f in files if f not in text]
    return f"{text} (params file: {', '.join(missing)})" if missing else text


def _mixed_lists(tree: object, prefix: str = "") -> list[str]:
    """``key: [values]`` of every list in a params-file tree whose elements differ in type
    (rcl refuses them, naming only a line)."""
    found: list[str] = []
    if isinstance(tree, dict):
        for key, value in tree.items():
            name = f"{prefix}.{key}" if prefix else str(key)
            found += _mixed_lists(value, name)
    elif isinstance(tree, list) and len(kinds := {type(v).__name__ for v in tree}) > 1:
        hint = (
            "write 2.0, not 2, in a list of doubles"
            if kinds == {"int", "float"}
            else "a list holds one type"
        )
        found.append(f"'{prefix.split('ros__parameters.', 1)[-1]}' {tree!r} mixes types ({hint})")
    return found


def _explain_params_error(files: list[str]) -> str:
    """What rcl's parse error means in the params files: the keys of mixed lists."""
    import yaml

    notes = []
    for path in files:
        try:
            with open(path, encoding="utf-8") as fh:
                tree = yaml.safe_load(fh)
        except (OSError, yaml.YAMLError):
            continue
        for item in _mixed_lists(tree):
            notes.append(f"{path}: {item}")
    return "; ".join(notes)


def _duplicate_keys(files: list[str]) -> str:
    """Keys given twice in one mapping of a params file (rcl keeps the last silently)."""
    import yaml

    found: list[str] = []

    class _Loader(yaml.SafeLoader):
        pass

    def _mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False):
        seen: dict[object, int] = {}
        for key_node, _ in node.value:
            key = loader.construct_object(key_node, deep=True)
            line = key_node.start_mark.line + 1
            if key in seen:
                found.append(f"{path}: '{key}' is given twice (lines {seen[key]} and {line})")
            seen.setdefault(key, line)
        return yaml.SafeLoader.construct_mapping(loader, node, deep)

    _Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping)
    for path in files:
        try:
            with open(path, encoding="utf-8") as fh:
                yaml.load(fh, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass
        except (OSError, yaml.YAMLError):
            continue
    return "; ".join(found)


def _build(factory: Callable[[], Node], files: list[str] = ()) -> Node | int:
    """The node (configured and active if it is a managed node with ``autostart``), or
    the exit code of a start-up error (one message naming the params file, no traceback)."""
    try:
        node = factory()
    except (KeyboardInterrupt, ExternalShutdownException):
        raise
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - every start-up error: exit 2
        return _startup_error(exc, files)
    if isinstance(node, ManagedNode) and node.autostart:
        node.trigger_configure()
        if node.configure_failure is not None:
            exc = node.configure_failure
            node.destroy_node()
            return _startup_error(exc, files)
        node.trigger_activate()
    return node


def _startup_error(exc: BaseException, files: list[str]) -> int:
    """Print the one ``[FATAL]`` line of a start-up error; its exit code (2)."""
    if isinstance(exc, ConfigError):
        return _fatal(_with_files(startup_reason(exc), list(files)))
    if isinstance(exc, SystemExit):
        return _fatal(f"start-up error: {startup_reason(exc)}")
    if os.environ.get(TRACEBACK_ENV) == "1":
        import traceback

        traceback.print_exception(exc)
    text = f"start-up error: {startup_reason(exc)}"
    return _fatal(f"{_with_files(text, list(files))} (set {TRACEBACK_ENV}=1 for the traceback)")


def run_node(factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Init, build the node, spin until it is finished or shut down, clean up.

    A node may set ``self.finished = True`` to end with exit code 0 (the plant at the end
    of its run); ``self.exit_code`` overrides the code. Every start-up error (a params file
    that rcl cannot parse or that names a variable ``y``/``on``/... unquoted, a
    configuration error, a user module that fails or exits on
    import) prints one ``[FATAL]`` line and gives exit code 2. SIGINT and SIGTERM end with
    exit code 0. BLAS is limited to one thread per library first (:mod:`chem_apc.blas`;
    ``CHEM_APC_BLAS_THREADS`` overrides).
    """
    argv = args if args is not None else sys.argv
    try:
        limit_blas_threads()
        executor_name()  # a mistyped CHEM_APC_EXECUTOR: one line, exit 2
        check_params_files(argv)  # before rcl reads an unquoted 'y' as true
    except ConfigError as exc:
        return _fatal(f"configuration error: {exc}")
    try:
        rclpy.init(args=argv)
    except RCLError as exc:
        hint = _explain_params_error(_params_files(args))
        reason = f"{_rcl_reason(exc)}: {hint}" if hint else _rcl_reason(exc)
        return _fatal(f"configuration error: {reason}")
    twice = _duplicate_keys(_params_files(args))
    if twice:
        rclpy.try_shutdown()
        return _fatal(f"configuration error: {twice}; the last would win silently: keep one")
    node = None
    code = 0
    try:
        built = _build(factory, _params_files(args))
        if isinstance(built, int):
            return built
        node = built
        executor = make_executor()
        executor.add_node(node)
        while rclpy.ok() and not getattr(node, "finished", False):
            executor.spin_once(timeout_sec=0.1)
        code = int(getattr(node, "exit_code", 0))
    except ConfigError as exc:
        code = _fatal(f"configuration error: {exc}")
    except (KeyboardInterrupt, ExternalShutdownException):
        code = int(getattr(node, "exit_code", 0)) if node is not None else 0
    except RuntimeError:
        # A signal shuts the context down from rclpy's own thread, racing the executor:
        # its wait ("the given context is not valid") or a take ("Unable to convert call
        # argument '0' to Python object", seen under load) can fail before rclpy.ok()
        # turns False. That is a clean shutdown too; any other error is raised.
        if not shutting_down():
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
