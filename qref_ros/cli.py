"""The ``qref`` command line: offline evaluation, figures, recording and the ROS pipeline."""
from __future__ import annotations

import argparse
import sys
from typing import Callable, Dict, Optional, Sequence

import numpy as np

from qref_ros.core.models import make_model, model_parameter_names
from qref_ros.params import load_parameter_file, PAPER_CONFIG_DIR

PAPER_FIGURES = (1, 2, 3, 4)


def paper_case(figure: int) -> Dict[str, object]:
    """Model name and parameters of paper figure 1–4 (5–8 reuse 1–4)."""
    return load_parameter_file(PAPER_CONFIG_DIR / f'paper_fig{(figure - 1) % 4 + 1}.yaml')


def _rates(args: argparse.Namespace) -> int:
    """Print the body rates of the paper's figures 1–4 as tables."""
    times = np.arange(0.0, args.duration + 0.5 * args.step, args.step)
    for figure in PAPER_FIGURES:
        params = paper_case(figure)
        name = str(params.pop('model'))
        model = make_model(name, **{k: params[k] for k in model_parameter_names(name)})
        rates = model.angular_velocity(times)
        print(f'Figure {figure}: model {name}, '
              + ', '.join(f'{k} = {v:g}' for k, v in model.params.items()))
        print(f'{"t, s":>8} {"w1, rad/s":>12} {"w2, rad/s":>12} {"w3, rad/s":>12} '
              f'{"|w|, rad/s":>12}')
        for t, w in zip(times, rates):
            print(f'{t:8.0f} {w[0]:12.6f} {w[1]:12.6f} {w[2]:12.6f} {np.linalg.norm(w):12.6f}')
        print()
    return 0


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0.0 or value == float('inf'):
        raise argparse.ArgumentTypeError(f'{text!r} is not allowed: must be a finite number > 0')
    return value


class _Parser(argparse.ArgumentParser):
    """Argparse that reports a usage error as one line and exit code 2."""

    def error(self, message: str) -> None:  # noqa: D102 - argparse hook
        self.exit(2, f'qref {self.prog.split()[-1]}: error: {message}\n')


def build_parser() -> argparse.ArgumentParser:
    """Return the ``qref`` argument parser with every subcommand."""
    parser = _Parser(prog='qref', description=__doc__)
    commands = parser.add_subparsers(dest='command', required=True, parser_class=_Parser)
    rates = commands.add_parser('rates', help='body rates of the paper figures 1-4')
    rates.add_argument('--duration', type=_positive, default=2000.0, help='model time, s')
    rates.add_argument('--step', type=_positive, default=100.0, help='table step, s')
    rates.set_defaults(handler=_rates)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the ``qref`` command; bad input gives one line on stderr and exit code 2."""
    args = build_parser().parse_args(argv)
    handler: Callable[[argparse.Namespace], int] = args.handler
    try:
        return handler(args)
    except ValueError as error:
        print(f'qref {args.command}: error: {error}', file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into e.g. `head`: stop quietly
        sys.stderr.close()
        return 0


if __name__ == '__main__':
    sys.exit(main())
