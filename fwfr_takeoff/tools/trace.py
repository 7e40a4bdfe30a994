"""
The time budget of one sample's path through the graph, from the nodes' trace files.

Each node of the control path started with `trace_file` (`fwfr-takeoff run --trace`)
writes, per sample, the CLOCK_MONOTONIC time (one clock for every process of the machine)
at which it took the sample's message and published its own. Joined by the sample's
stamp, they give each hop (the DDS delivery from one process to the next) and each node's
own time (take to publish), and the whole loop from the plant's publish to its take of
the command.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

# (label, node of the start, its event, node of the end, its event), in path order
_ADRC = (('plant -> gpi_observer (DDS)', 'plant', 'publish', 'gpi_observer', 'take'),
         ('gpi_observer (compute)', 'gpi_observer', 'take', 'gpi_observer', 'publish'),
         ('gpi_observer -> controller (DDS)', 'gpi_observer', 'publish', 'controller',
          'take_estimate'),
         ('plant -> controller (DDS, state)', 'plant', 'publish', 'controller', 'take_state'))
_COMMON = (('controller (compute)', 'controller', None, 'controller', 'publish'),
           ('controller -> plant (DDS)', 'controller', 'publish', 'plant', 'take'),
           ('whole loop: plant publish -> plant take', 'plant', 'publish', 'plant', 'take'))


def read_traces(folder: Path) -> dict:
    """{(node, event): {stamp_ns: monotonic_ns}} of every *.trace.csv in folder."""
    events: dict = {}
    for path in sorted(Path(folder).glob('*.trace.csv')):
        with open(path, newline='') as stream:
            for row in csv.DictReader(stream):
                table = events.setdefault((row['node'], row['event']), {})
                table.setdefault(int(row['stamp_ns']), int(row['monotonic_ns']))  # first
    return events


def hop_budget(folder: Path) -> list:
    """[(label, samples, p50_ms, p99_ms, max_ms)] along the path, from the traces in folder."""
    events = read_traces(folder)
    uses_observer = ('controller', 'take_estimate') in events
    rows = []
    for label, start_node, start_event, end_node, end_event in \
            (_ADRC if uses_observer else _ADRC[3:]) + _COMMON:
        if start_event is None:   # the controller starts once its last input is in
            start_event = 'take_estimate' if uses_observer else 'take_state'
        start, end = events.get((start_node, start_event)), events.get((end_node, end_event))
        if not start or not end:
            continue
        stamps = sorted(set(start) & set(end))
        if not stamps:
            continue
        spans = np.array([end[s] - start[s] for s in stamps]) / 1e6
        rows.append((label, len(stamps), float(np.percentile(spans, 50)),
                     float(np.percentile(spans, 99)), float(spans.max())))
    return rows


def format_budget(rows: list) -> str:
    lines = [f"  {'hop':<42} {'samples':>8} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}"]
    lines += [f'  {label:<42} {n:>8} {p50:>8.3f} {p99:>8.3f} {top:>8.3f}'
              for label, n, p50, p99, top in rows]
    return '\n'.join(lines)
