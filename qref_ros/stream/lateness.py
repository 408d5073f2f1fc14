"""Per-tact lateness of a real-time publisher in constant memory (send − due time, ns)."""
from __future__ import annotations

from typing import Any, Dict, List, Tuple

import numpy as np

HISTOGRAM_FINE_NS = 1000
"""Lateness histogram: 1 µs bins up to 20 ms, then 100 µs bins up to 2 s, then one overflow."""
HISTOGRAM_FINE_BINS = 20000
HISTOGRAM_COARSE_NS = 100_000
HISTOGRAM_COARSE_BINS = 19800
WINDOW = 1000
"""Tacts in the first and in the last window of the lateness statistics."""


class LatenessStats:
    """
    Per-tact lateness in constant memory: histogram percentiles, max, first and last window.

    Percentiles are exact to the bin (1 µs below 20 ms). The mean of the first and of the
    last ``WINDOW`` tacts shows cumulative lag: on an absolute schedule it does not grow.
    """

    def __init__(self, path: str = '', late_limit_ns: int = 0) -> None:
        self.late_limit_ns = late_limit_ns
        """A tact later than this counts in ``over_limit`` (one tact period; 0: none)."""
        self.over_limit = 0
        self.count = 0
        self.max_ns = 0
        self.total_ns = 0
        self.over_1ms = 0
        self.bins = np.zeros(HISTOGRAM_FINE_BINS + HISTOGRAM_COARSE_BINS + 1, dtype=np.int64)
        self.first: List[int] = []
        self.last = np.zeros(WINDOW, dtype=np.int64)
        self._raw = np.zeros(4096, dtype=np.int64)
        self._raw_used = 0
        self._file = open(path, 'wb') if path else None

    def add(self, lateness_ns: int) -> None:
        """Take the lateness of one tact."""
        late = max(0, int(lateness_ns))
        index = late // HISTOGRAM_FINE_NS
        if index >= HISTOGRAM_FINE_BINS:
            index = min(HISTOGRAM_FINE_BINS + (late - HISTOGRAM_FINE_BINS * HISTOGRAM_FINE_NS)
                        // HISTOGRAM_COARSE_NS, self.bins.size - 1)
        self.bins[index] += 1
        if len(self.first) < WINDOW:
            self.first.append(late)
        self.last[self.count % WINDOW] = late
        self.count += 1
        self.total_ns += late
        self.over_1ms += late >= 1_000_000
        self.over_limit += 0 < self.late_limit_ns < late
        self.max_ns = max(self.max_ns, late)
        if self._file is not None:
            self._raw[self._raw_used] = late
            self._raw_used += 1
            if self._raw_used == self._raw.size:
                self._dump()

    def _dump(self) -> None:
        self._file.write(self._raw[:self._raw_used].tobytes())
        self._raw_used = 0

    def percentile_ns(self, q: float) -> int:
        """Upper edge of the bin holding the q-th percentile (0 < q ≤ 100), at most the max."""
        if self.count == 0:
            return 0
        rank = max(1, int(np.ceil(q / 100.0 * self.count)))
        index = int(np.searchsorted(np.cumsum(self.bins), rank))
        if index < HISTOGRAM_FINE_BINS:
            upper = (index + 1) * HISTOGRAM_FINE_NS
        else:
            upper = (HISTOGRAM_FINE_BINS * HISTOGRAM_FINE_NS
                     + (index - HISTOGRAM_FINE_BINS + 1) * HISTOGRAM_COARSE_NS)
        return min(upper, self.max_ns)

    def windows_ns(self) -> Tuple[float, float]:
        """Mean lateness of the first and of the last ``WINDOW`` tacts, ns."""
        if self.count == 0:
            return 0.0, 0.0
        last = self.last if self.count >= WINDOW else self.last[:self.count]
        return float(np.mean(self.first)), float(np.mean(last))

    def summary(self) -> Dict[str, Any]:
        """Figures of ``emulator/status`` and of the exit line, in µs."""
        first, last = self.windows_ns()
        return {'tacts_timed': self.count,
                'lateness_p50_us': self.percentile_ns(50) / 1e3,
                'lateness_p99_us': self.percentile_ns(99) / 1e3,
                'lateness_max_us': self.max_ns / 1e3,
                'lateness_mean_us': self.total_ns / max(1, self.count) / 1e3,
                'lateness_first_window_mean_us': first / 1e3,
                'lateness_last_window_mean_us': last / 1e3,
                'late_over_1ms': self.over_1ms}

    def close(self) -> None:
        """Write what is buffered to ``lateness_file`` and close it."""
        if self._file is not None:
            self._dump()
            self._file.close()
            self._file = None

    def line(self, scheduling: str, unit: str = 'tacts') -> str:
        """One line with the figures of the run (``unit``: what was timed)."""
        s = self.summary()
        return (f'lateness over {s["tacts_timed"]} {unit}: p50 {s["lateness_p50_us"]:.0f} us, '
                f'p99 {s["lateness_p99_us"]:.0f} us, max {s["lateness_max_us"]:.0f} us; mean of '
                f'the first/last {WINDOW} {s["lateness_first_window_mean_us"]:.0f}/'
                f'{s["lateness_last_window_mean_us"]:.0f} us; {s["late_over_1ms"]} over 1 ms '
                f'({scheduling} scheduling)')
