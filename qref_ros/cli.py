"""The ``qref`` command line: offline evaluation, figures, recording and the ROS pipeline."""
from __future__ import annotations

import argparse
import sys
from typing import Callable, Optional, Sequence

from qref_ros.commands import allan, bags, live, offline, sweep

COMMAND_GROUPS = (offline, sweep, bags, live, allan)
"""Modules whose ``register`` adds their subcommands, in help order."""


class _Parser(argparse.ArgumentParser):
    """Argparse that reports a usage error as one line and exit code 2."""

    def error(self, message: str) -> None:  # noqa: D102 - argparse hook
        name = self.prog.split()[-1]
        self.exit(2, f'{"qref" if name == "qref" else "qref " + name}: error: {message}\n')


def build_parser() -> argparse.ArgumentParser:
    """Return the ``qref`` argument parser with every subcommand."""
    parser = _Parser(prog='qref', description=__doc__)
    commands = parser.add_subparsers(dest='command', required=True, parser_class=_Parser)
    for group in COMMAND_GROUPS:
        group.register(commands)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the ``qref`` command; bad input gives one line on stderr and exit code 2."""
    args, extra = build_parser().parse_known_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # for the run description
    if extra:
        print(f'qref {args.command}: error: unrecognized arguments: {" ".join(extra)}',
              file=sys.stderr)
        return 2
    handler: Callable[[argparse.Namespace], int] = args.handler
    try:
        return handler(args)
    except ValueError as error:  # BagError included
        print(f'qref {args.command}: error: {error}', file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into e.g. `head`: stop quietly
        sys.stderr.close()
        return 0


if __name__ == '__main__':
    sys.exit(main())
