"""
The time budget of one sample's path through the graph, from the nodes' trace files.

Each node of the control path started with `trace_file` (`fwfr-takeoff run --trace`)
writes, per sample, the CLOCK_MONOTONIC time (one clock for every process of the machine)
at which it took the sample's message and published its own. Joined by the sample's
stamp, they give each hop (the DDS delivery from one process to the next) and each node's
own time (take to publish), and the whole loop from the plant's publish to its take of
the command. Through the serial bridge the plant also traces the STATE's arrival from the
link's reader thread and the COMMAND's write; `nucleo-emulator --trace` adds the board's
side (its cycle, the STATE written to the port, the COMMAND read off it, and by when it had
to be read), so the path is timed from the Nucleo's cycle back to the Nucleo, and each
answer that missed its cycle is put down to the hop that grew most.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..core.bridge.bringup import LINK_RATES
from ..core.bridge.bringup import answers_in_time_by_rate as by_rate
from ..core.bridge.bringup import format_rates as rates_text

# (label, node of the start, its event, node of the end, its event), in path order
_NUCLEO_OUT = (('Nucleo: cycle due -> cycle run (its wake-up)', 'nucleo', 'tick', 'nucleo',
                'cycle'),
               ('Nucleo cycle -> STATE on the port (wire)', 'nucleo', 'cycle', 'nucleo',
                'state_out'),
               ('port -> link reader thread (pty, wake-up)', 'nucleo', 'state_out', 'plant',
                'arrive'))
_BRIDGE_IN = (('serial read -> /joint_states (bridge)', 'plant', 'arrive', 'plant',
               'publish'),)
_ADRC = (('plant -> gpi_observer (DDS)', 'plant', 'publish', 'gpi_observer', 'take'),
         ('gpi_observer (compute)', 'gpi_observer', 'take', 'gpi_observer', 'publish'),
         ('gpi_observer -> controller (DDS)', 'gpi_observer', 'publish', 'controller',
          'take_estimate'))
_STATE_TO_CONTROLLER = (('plant -> controller (DDS, state)', 'plant', 'publish', 'controller',
                         'take_state'),)
_COMMON = (('controller (compute)', 'controller', None, 'controller', 'publish'),
           ('controller -> plant (DDS)', 'controller', 'publish', 'plant', 'take'),
           ('whole loop: plant publish -> plant take', 'plant', 'publish', 'plant', 'take'))
_BRIDGE_OUT = (('plant take -> serial write (bridge)', 'plant', 'take', 'plant', 'write'),
               ('STATE in -> COMMAND out (bridge)', 'plant', 'arrive', 'plant', 'write'))
_NUCLEO_BACK = (('serial write -> Nucleo reads it (pty, wake-up)', 'plant', 'write', 'nucleo',
                 'command_in'),
                ('Nucleo cycle -> COMMAND read (round trip)', 'nucleo', 'cycle', 'nucleo',
                 'command_in'))
# the hops one after the other from the Nucleo's cycle to its read of the answer: a miss
# is put down to the one of them furthest above its median
_CHAIN_ENDS = ('Nucleo: cycle due -> cycle run (its wake-up)',
               'Nucleo cycle -> STATE on the port (wire)',
               'port -> link reader thread (pty, wake-up)',
               'serial read -> /joint_states (bridge)'), (
    'controller (compute)', 'controller -> plant (DDS)', 'plant take -> serial write (bridge)',
    'serial write -> Nucleo reads it (pty, wake-up)')
_CHAIN_ADRC = _CHAIN_ENDS[0] + tuple(hop[0] for hop in _ADRC) + _CHAIN_ENDS[1]
_CHAIN_STATE = _CHAIN_ENDS[0] + (_STATE_TO_CONTROLLER[0][0],) + _CHAIN_ENDS[1]


def read_traces(folder: Path) -> dict:
    """{(node, event): {stamp_ns: monotonic_ns}} of every *.trace.csv in folder."""
    events: dict = {}
    for path in sorted(Path(folder).glob('*.trace.csv')):
        with open(path, newline='') as stream:
            for row in csv.DictReader(stream):
                table = events.setdefault((row['node'], row['event']), {})
                table.setdefault(int(row['stamp_ns']), int(row['monotonic_ns']))  # first
    return events


def _spans(events: dict) -> tuple:
    """({label: {stamp: span ms}} of every hop both ends of which were traced, the chain)."""
    uses_observer = ('controller', 'take_estimate') in events
    path = (_NUCLEO_OUT + _BRIDGE_IN + (_ADRC if uses_observer else ()) + _STATE_TO_CONTROLLER
            + _COMMON + _BRIDGE_OUT + _NUCLEO_BACK)
    spans = {}
    for label, start_node, start_event, end_node, end_event in path:
        if start_event is None:   # the controller starts once its last input is in
            start_event = 'take_estimate' if uses_observer else 'take_state'
        start, end = events.get((start_node, start_event)), events.get((end_node, end_event))
        if start and end:
            both = sorted(set(start) & set(end))
            if both:
                spans[label] = {s: (end[s] - start[s]) / 1e6 for s in both}
    return spans, (_CHAIN_ADRC if uses_observer else _CHAIN_STATE)


def hop_budget(folder: Path) -> list:
    """[(label, samples, p50_ms, p99_ms, max_ms)] along the path, from the traces in folder."""
    spans, _ = _spans(read_traces(folder))
    rows = []
    for label, by_stamp in spans.items():
        values = np.fromiter(by_stamp.values(), float)
        rows.append((label, len(values), float(np.percentile(values, 50)),
                     float(np.percentile(values, 99)), float(values.max())))
    return rows


def missed_cycles(folder: Path) -> dict:
    """
    Count the answers the Nucleo read too late for their cycle, by the hop that grew most.

    {'answers': read answers with a deadline, 'missed': how many came after it,
    'by_hop': {label: misses whose span there was furthest above that hop's median}}; empty
    without the board's trace (`nucleo-emulator --trace`).
    """
    events = read_traces(folder)
    read, deadline = events.get(('nucleo', 'command_in')), events.get(('nucleo', 'deadline'))
    if not read or not deadline:
        return {}
    spans, chain = _spans(events)
    medians = {label: float(np.median(list(spans[label].values())))
               for label in chain if label in spans}
    answered = sorted(set(read) & set(deadline))
    late = [s for s in answered if read[s] > deadline[s]]
    by_hop: dict = {}
    for stamp in late:
        excess = {label: spans[label][stamp] - median for label, median in medians.items()
                  if stamp in spans[label]}
        if excess:
            worst = max(excess, key=excess.get)
            by_hop[worst] = by_hop.get(worst, 0) + 1
    return {'answers': len(answered), 'missed': len(late),
            'by_hop': dict(sorted(by_hop.items(), key=lambda item: -item[1]))}


def format_budget(rows: list, misses: dict | None = None) -> str:
    lines = [f"  {'hop':<48} {'samples':>8} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}"]
    lines += [f'  {label:<48} {n:>8} {p50:>8.3f} {p99:>8.3f} {top:>8.3f}'
              for label, n, p50, p99, top in rows]
    if misses:
        share = 100.0 * misses['missed'] / max(1, misses['answers'])
        lines.append(f"  answers read after their deadline: {misses['missed']} of "
                     f"{misses['answers']} ({share:.2f} %)"
                     + (', each put down to the hop furthest above its median:'
                        if misses['by_hop'] else ''))
        lines += [f'    {label:<46} {count:>8}' for label, count in misses['by_hop'].items()]
    return '\n'.join(lines)


def answers_in_time_by_rate(folder: Path, rates=LINK_RATES, most_cycles: int = 3) -> tuple:
    """
    Say which link rate and answer_cycles would have kept this run's answers on their cycle.

    (rows, what was timed): rows of core.bridge.bringup.answers_in_time_by_rate. The time
    off the wire is, with the board's trace (`nucleo-emulator --trace`), from the STATE's
    last byte on the port to the COMMAND read off it (the port's way both ways and the
    bridge); without it, the bridge's STATE in -> COMMAND out, which leaves out the USB's
    (or the port's) way after the write. ([], '') without the bridge's trace.
    """
    events = read_traces(folder)
    start, end = events.get(('nucleo', 'state_out')), events.get(('nucleo', 'command_in'))
    what = 'the STATE on the port to the COMMAND read off it'
    if not start or not end:
        start, end = events.get(('plant', 'arrive')), events.get(('plant', 'write'))
        what = 'the bridge\'s STATE in -> COMMAND out; the way back after the write not in it'
    stamps = sorted(set(start or ()) & set(end or ()))
    if len(stamps) < 2:
        return [], ''
    period_ns = int(np.diff(stamps).min())
    off_wire_ms = np.array([end[s] - start[s] for s in stamps]) / 1e6
    return by_rate(off_wire_ms, 1e9 / period_ns, rates, most_cycles), what


def format_rates(timed: tuple, share: float = 0.999) -> str:
    """Print answers_in_time_by_rate's table; * marks the least answer_cycles keeping share."""
    return rates_text(*timed, share)
