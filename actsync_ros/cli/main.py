"""The `actsync` command: argument parsing and error reporting only."""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from .. import __version__

__all__ = ["main", "build_parser"]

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
    if argv[:1] == ["monitor"]:  # ROS arguments are not ours to parse
        try:
            from ..ros.monitor import main as monitor_main

            return int(monitor_main(["monitor", *argv[1:]]) or 0)
        except KeyboardInterrupt:  # Ctrl-C before ROS took over the signal
            return 130
    args = build_parser().parse_args(argv)
    from ..core.errors import CoreError

    try:
        return int(args.func(args) or 0)
    except CoreError as err:
        print(f"actsync: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as err:
        print(f"actsync: error: {err.filename or ''}: {err.strerror or err}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("actsync: interrupted; nothing half-written was left behind", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
