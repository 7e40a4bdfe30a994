"""
State-to-command latency of a real-time run: percentiles over the whole run at a fixed cost.

The plant reports p50, p99 and max on /diagnostics every second. Sorting every latency of
the run for that (numpy.percentile of a list that grows by 500 a second) took milliseconds
inside the loop by the end of a 60 s run and made the next command late. A histogram of
`RESOLUTION_NS` bins costs the same at any length: a percentile is exact to one bin (the
upper edge is reported), the maximum is exact.
"""
from __future__ import annotations

import numpy as np

RESOLUTION_NS = 10_000          # 0.01 ms bins
RANGE_NS = 200_000_000          # latencies above 200 ms fall into the last bin


class LatencyHistogram:
    """Latencies (int ns) of one run."""

    def __init__(self):
        self.counts = np.zeros(RANGE_NS // RESOLUTION_NS + 1, dtype=np.int64)
        self.total = 0
        self.max_ns = 0

    def add(self, latency_ns: int) -> None:
        latency_ns = max(0, int(latency_ns))
        self.counts[min(latency_ns // RESOLUTION_NS, len(self.counts) - 1)] += 1
        self.total += 1
        self.max_ns = max(self.max_ns, latency_ns)

    def __bool__(self) -> bool:
        return self.total > 0

    def percentile_ms(self, percent: float) -> float:
        """Return the upper edge (ms) of the bin holding the percentile; 0 when empty."""
        if not self.total:
            return 0.0
        rank = int(np.searchsorted(np.cumsum(self.counts), percent / 100.0 * self.total))
        return min((rank + 1) * RESOLUTION_NS, max(self.max_ns, 1)) / 1e6

    def diagnostics(self) -> list:
        """[(key, value)] for /diagnostics: latency_p50_ms, latency_p99_ms, latency_max_ms."""
        if not self.total:
            return []
        return [('latency_p50_ms', f'{self.percentile_ms(50):.4f}'),
                ('latency_p99_ms', f'{self.percentile_ms(99):.4f}'),
                ('latency_max_ms', f'{self.max_ns / 1e6:.4f}')]
