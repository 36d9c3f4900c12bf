"""The `actsync` command: argument parsing and error reporting only."""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING

from .. import __version__

if TYPE_CHECKING:
    from ..io.interrupt import Interrupted

__all__ = ["main", "build_parser", "monitor_script", "sim_teleop_script", "dashboard_script"]

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, as everywhere else
        self.exit(EXIT_USAGE, f"actsync: error: {message} (see actsync --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from . import audit_cmds, extra_cmds

    p = _Parser(prog="actsync", description="Audit and repair temporal action-label "
                "misalignment in robot demonstration logs.")
    p.add_argument("--version", action="version", version=f"actsync_ros {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    audit_cmds.register(sub)
    extra_cmds.register(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv:  # a command whose extra is missing says so before its arguments are judged
        missing = _missing_extra(argv[0])
        if missing is not None:
            return missing
    if argv[:1] == ["monitor"]:  # ROS arguments are not ours to parse
        try:
            from ..ros.monitor import main as monitor_main

            return int(monitor_main(["monitor", *argv[1:]]) or 0)
        except KeyboardInterrupt:  # Ctrl-C before ROS took over the signal
            return 130
    try:
        args = build_parser().parse_args(argv)
    except KeyboardInterrupt:  # Ctrl-C while the subcommands' modules are still importing
        from ..io.interrupt import Interrupted

        return _interrupted(Interrupted(2))
    if getattr(args, "engine", None) == "ray":
        missing = _missing_extra(args.command, "ray")
        if missing is not None:
            return missing
    from ..io.interrupt import InterruptGuard, Interrupted, raise_if_interrupted

    guard = InterruptGuard()
    try:
        with guard:  # SIGINT and SIGTERM stop the run: exit 130 / 143
            code = int(args.func(args) or 0)
            raise_if_interrupted()  # one swallowed by an extension's cleanup still counts
            return code
    except Interrupted as err:
        return _interrupted(err)
    except Exception as err:
        if guard.pending is not None:
            # The signal broke something on its way out (a lazy import it landed in, such as
            # pyarrow importing pandas) and another exception surfaced: the writers clean up
            # on any exception, so this is the interruption, not a failure.
            return _interrupted(Interrupted(guard.pending))
        status = _error_status(err)
        if status is None:
            raise
        return status
    except KeyboardInterrupt:  # after the guard gave SIGINT back: the run had finished
        return _interrupted(Interrupted(2))


def monitor_script() -> int:
    """Console script ``monitor`` (``ros2 run actsync_ros monitor``)."""
    return _script("monitor", "monitor")


def sim_teleop_script() -> int:
    """Console script ``sim_teleop``."""
    return _script("sim-teleop", "sim_teleop")


def dashboard_script() -> int:
    """Console script ``dashboard``."""
    return _script("dashboard", "dashboard")


def _script(command: str, module: str) -> int:
    """A ROS console script: its ``main`` in ``actsync_ros.ros``, once its extras are here."""
    missing = _missing_extra(command)
    if missing is not None:
        return missing
    import importlib

    return int(importlib.import_module(f"..ros.{module}", __package__).main() or 0)


def _missing_extra(command: str, engine: str | None = None) -> int | None:
    """Exit 2 with one line naming the extra to install when ``command`` needs one that is
    missing; None when everything it needs is there."""
    from .extras import missing_extra_message, missing_extras

    missing = missing_extras(command, engine)
    if not missing:
        return None
    print(missing_extra_message(command, missing, engine), file=sys.stderr)
    return EXIT_USAGE


def _interrupted(err: Interrupted) -> int:
    print(f"actsync: interrupted ({err}); nothing half-written was left behind",
          file=sys.stderr)
    return err.exit_code


def _error_status(err: Exception) -> int | None:
    """One line and the exit status for an error that ended a command (None: not ours to
    report, a bug: it propagates with its traceback)."""
    from ..core.errors import CoreError

    if isinstance(err, CoreError):
        print(f"actsync: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    if isinstance(err, BrokenPipeError):  # `actsync audit X --json - | head`: the reader left
        _silence_stdout()
        return 0
    if isinstance(err, OSError):
        where = f"{err.filename}: " if err.filename else ""
        print(f"actsync: error: {where}{err.strerror or err}", file=sys.stderr)
        return EXIT_USAGE
    return None


def _silence_stdout() -> None:
    """Point stdout at /dev/null so that the interpreter's final flush finds no broken pipe."""
    import os

    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        return  # not a real file (captured output)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, fd)
    os.close(devnull)


if __name__ == "__main__":
    sys.exit(main())
