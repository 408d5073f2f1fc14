"""What the commands print: the progress bar, drift summary lines, warnings."""
from __future__ import annotations

import argparse
import sys
import time
from typing import List, Optional, TextIO

from qref_ros.core.drift import DriftSummary, WRAP_WARNING_RAD

PROGRESS_AFTER_S = 2.0


def is_terminal(stream: TextIO) -> bool:
    """Tell whether ``stream`` is a terminal (a closed or detached stream is not)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False


class Progress:
    """
    Progress on stderr, shown only once a run has taken ``after_s``.

    On a terminal: a one-line bar redrawn in place (carriage return). Elsewhere (a log
    file, CI, a pipe): no carriage return, a plain line at each tenth of the run reached
    (``record: 30 % (150 of 500, 2.6 s, 6.1 s left)``), so a log holds a few readable lines.
    ``terminal`` None: ask the stream (``isatty``).
    """

    def __init__(self, label: str, stream: TextIO = sys.stderr,
                 after_s: float = PROGRESS_AFTER_S, unit: Optional[str] = None,
                 terminal: Optional[bool] = None) -> None:
        self.label = label
        self.stream = stream
        self.after_s = after_s
        self.unit = unit
        """Name of the units counted (e.g. 'cases'): the bar then shows their rate."""
        self.terminal = is_terminal(stream) if terminal is None else terminal
        self.begin = time.monotonic()
        self.last_draw = -1.0
        self.drawn = False
        self.tenths = 0
        """Tenths of the run already reported by a plain line (off a terminal)."""

    def __call__(self, done: int, total: int) -> None:
        """Report ``done`` of ``total`` units."""
        now = time.monotonic() - self.begin
        if now < self.after_s:
            return
        fraction = min(done / total, 1.0) if total else 1.0
        eta = now / fraction - now if fraction > 0 else 0.0
        if not self.terminal:
            tenths = int(10 * fraction + 1e-9)
            if tenths > self.tenths:
                self.tenths = tenths
                unit = f' {self.unit}' if self.unit else ''
                self.stream.write(f'{self.label}: {10 * tenths} % ({done} of {total}{unit}, '
                                  f'{now:.1f} s, {eta:.1f} s left)\n')
                self.stream.flush()
            return
        if now - self.last_draw < 0.2 and done < total:
            return
        bar = '#' * int(30 * fraction)
        rate = f' {done / now:,.1f} {self.unit}/s,' if self.unit and now > 0 else ''
        self.stream.write(f'\r{self.label} [{bar:<30}] {100 * fraction:5.1f}%{rate} '
                          f'{now:6.1f} s, {eta:6.1f} s left')
        self.stream.flush()
        self.last_draw = now
        self.drawn = True

    def close(self) -> None:
        """End the bar's line if one was drawn (plain lines end themselves)."""
        if self.drawn:
            self.stream.write('\n')
            self.stream.flush()


def progress(args: argparse.Namespace, label: str) -> Optional[Progress]:
    """Return a progress bar unless ``--quiet``."""
    return None if getattr(args, 'quiet', False) else Progress(label)


def warn_wrap(command: str, summary: DriftSummary) -> None:
    """Warn when the error came near π, where φ wraps and the fit means nothing."""
    if summary.max_error_rad > WRAP_WARNING_RAD:
        print(f'qref {command}: warning: max error {summary.max_error_rad:.3g} rad is near π, '
              'where φ wraps; the LS drift fit is meaningless (shorten --duration or --dt)',
              file=sys.stderr)


def summary_lines(summary: DriftSummary) -> List[str]:
    """Return the drift summary as aligned lines."""
    rate = ', '.join(f'{x:.6e}' for x in summary.drift_rate_rad_s)
    final = ', '.join(f'{x:.6e}' for x in summary.final_error_rad)
    return [f'  drift rate        [{rate}] rad/s',
            f'  |drift rate|      {summary.drift_rate_deg_h:.6e} deg/h',
            f'  max error         {summary.max_error_rad:.6e} rad',
            f'  final error       [{final}] rad',
            f'  harmonic ampl.    {summary.harmonic_amplitude_rad:.6e} rad']
