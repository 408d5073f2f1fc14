"""What the commands print: the progress bar, drift summary lines, warnings."""
from __future__ import annotations

import argparse
import sys
import time
from typing import List, Optional, TextIO

from qref_ros.core.drift import DriftSummary, WRAP_WARNING_RAD

PROGRESS_AFTER_S = 2.0


class Progress:
    """A one-line progress bar on stderr, drawn only once a run has taken ``after_s``."""

    def __init__(self, label: str, stream: TextIO = sys.stderr,
                 after_s: float = PROGRESS_AFTER_S, unit: Optional[str] = None) -> None:
        self.label = label
        self.stream = stream
        self.after_s = after_s
        self.unit = unit
        """Name of the units counted (e.g. 'cases'): the bar then shows their rate."""
        self.begin = time.monotonic()
        self.last_draw = -1.0
        self.drawn = False

    def __call__(self, done: int, total: int) -> None:
        """Report ``done`` of ``total`` units."""
        now = time.monotonic() - self.begin
        if now < self.after_s or (now - self.last_draw < 0.2 and done < total):
            return
        fraction = done / total if total else 1.0
        eta = now / fraction - now if fraction > 0 else 0.0
        bar = '#' * int(30 * fraction)
        rate = f' {done / now:,.1f} {self.unit}/s,' if self.unit and now > 0 else ''
        self.stream.write(f'\r{self.label} [{bar:<30}] {100 * fraction:5.1f}%{rate} '
                          f'{now:6.1f} s, {eta:6.1f} s left')
        self.stream.flush()
        self.last_draw = now
        self.drawn = True

    def close(self) -> None:
        """End the bar's line if one was drawn."""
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
