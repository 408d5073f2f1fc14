"""The ``qref`` command line: offline evaluation, figures, sweeps, bags and the ROS pipeline."""
from __future__ import annotations

import argparse
import difflib
import sys
from typing import Any, Callable, Optional, Sequence, TextIO

from qref_ros.signals import Interrupted, raising


SUCCESS, FAILED, BAD_INPUT = 0, 1, 2
"""Exit codes (docs/cli.md, Exit codes): done; failed or data lost; bad input, refused before
any work. A signal ends a command with 128 + its number (signals.Interrupted.exit_code)."""


def command_groups() -> tuple:
    """Return the modules whose ``register`` adds their subcommands, in help order."""
    from qref_ros.cli import allan, bags, imu, live, offline, play, sweep

    return (offline, sweep, bags, live, play, allan, imu)


class _Parser(argparse.ArgumentParser):
    """
    Argparse that reports a usage error as one line and exit code 2, and takes no abbreviation.

    ``--dur`` is not ``--duration``: an option is taken only as spelt (``allow_abbrev`` is
    off for the parser and every subparser), and one not spelt right is refused with the
    nearest names (``unknown_options``).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs['allow_abbrev'] = False
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:  # noqa: D102 - argparse hook
        words = self.prog.split()[1:]  # 'qref imu show' for a subcommand's subcommand
        self.exit(2, f'{" ".join(["qref", *words])}: error: {message}\n')


def build_parser() -> argparse.ArgumentParser:
    """Return the ``qref`` argument parser with every subcommand."""
    parser = _Parser(prog='qref', description=__doc__)
    commands = parser.add_subparsers(dest='command', required=True, parser_class=_Parser)
    for group in command_groups():
        group.register(commands)
    return parser


def unknown_options(command: str, extra: Sequence[str],
                    parser: argparse.ArgumentParser) -> str:
    """
    Return the one error line of the words ``parser`` did not take, with the nearest names.

    As a node suggests the parameter it has (``did you mean duration?``), each unknown option
    gets the options it begins (an abbreviation, which is not taken), else difflib's closest
    match; an option of the command given before it is told to go after it.
    """
    options = sorted(o for o in parser._option_string_actions if o.startswith('--'))
    hints = []
    for word in extra:
        given = word.split('=', 1)[0]
        if not given.startswith('--') or given == '--':
            continue
        if given in options:
            hints.append((given, f'an option of {command} goes after it: {command} {given}'))
            continue
        begun = [o for o in options if o.startswith(given)]
        if begun:
            hints.append((given, f'abbreviations are not taken: did you mean '
                                 f'{" or ".join(begun)}?'))
            continue
        near = difflib.get_close_matches(given, options, n=1, cutoff=0.6)
        if near:
            hints.append((given, f'did you mean {near[0]}?'))
    line = f'unrecognized arguments: {" ".join(extra)}'
    if len(hints) == 1:
        return f'{line} ({hints[0][1]})'
    if hints:
        return f'{line} (' + '; '.join(f'{given}: {hint}' for given, hint in hints) + ')'
    return line


def _chosen(parser: argparse.ArgumentParser, args: argparse.Namespace
            ) -> argparse.ArgumentParser:
    """Return the subparser ``args`` chose, down to a subcommand's own (``qref imu show``)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            chosen = getattr(args, action.dest, None)
            if chosen in action.choices:
                return _chosen(action.choices[chosen], args)
    return parser


def _tolerant(stream: TextIO) -> None:
    """Let a stream whose encoding lacks a character (e.g. ASCII) print it escaped."""
    reconfigure = getattr(stream, 'reconfigure', None)
    if reconfigure is not None:
        try:
            reconfigure(errors='backslashreplace')
        except (ValueError, OSError):  # a closed or detached stream: leave it
            pass


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run the ``qref`` command; bad input gives one line on stderr and exit code 2.

    A failure during the run, after the input was accepted (a bag write that lost data, an
    output that could not be written: BagWriteFailed, OSError), gives one line and exit code
    1. SIGINT and SIGTERM end a command with one line saying what was kept and exit code 130
    or 143 (128 + the signal); from the start, so even one while loading ends that way.
    """
    for stream in (sys.stdout, sys.stderr):
        _tolerant(stream)
    words = [a for a in (sys.argv[1:] if argv is None else argv) if not a.startswith('-')]
    name = f'qref {words[0]}' if words and words[0].replace('-', '').isalpha() else 'qref'
    try:
        with raising():
            parser = build_parser()
            args, extra = parser.parse_known_args(argv)
            args.argv = list(sys.argv[1:] if argv is None else argv)  # the run description's
            chosen = _chosen(parser, args)
            name = ' '.join(['qref', *chosen.prog.split()[1:]])
            if extra:
                line = unknown_options(name, extra, chosen)
                print(f'{name}: error: {line}', file=sys.stderr)
                return BAD_INPUT
            handler: Callable[[argparse.Namespace], int] = args.handler
            return handler(args)
    except Interrupted as stop:
        print(f'{name}: {stop}', file=sys.stderr)
        return stop.exit_code
    except ValueError as error:  # BagError included
        from qref_ros.bag.errors import BagWriteFailed

        print(f'{name}: error: {error}', file=sys.stderr)
        return FAILED if isinstance(error, BagWriteFailed) else BAD_INPUT
    except BrokenPipeError:  # output piped into e.g. `head`: stop quietly
        sys.stderr.close()
        return SUCCESS
    except OSError as error:  # writing an output failed during the run (a full disk, EIO)
        where = f': {error.filename}' if error.filename else ''
        print(f'{name}: error: {error.strerror or error}{where}', file=sys.stderr)
        return FAILED


if __name__ == '__main__':
    sys.exit(main())
