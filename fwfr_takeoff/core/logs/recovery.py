"""
Samples the recorder missed, asked for again (ROS-free).

Fast DDS now and then loses a writer's first sample to a recorder that is short of CPU
(several graphs starting at once beside a CPU hog), although both sides of the match were
seen before it: the reliable protocol never repairs it. So the recorder, once the run has
ended, names the samples of each per-sample stream it does not hold on
/fwfr/recorder/missing, and the nodes that wrote them publish them again from what they
kept: the first FIRST and the last LAST messages of each stream (a minute at 500 Hz and
the writers' history: a few MB a stream). The recorder writes a stamp of a stream once (a
sample sent again is not written twice); a sample sent again is in the log after the ones
that came in time (its log time is when it came), and readers of the log take the samples
by stamp. A recorder restarted during the run gets in the same way what its segment
missed while DDS matched it, from its first sample on (from the run's first where it
held none).
"""
from __future__ import annotations

import json
import struct
from collections import deque
from typing import Dict, Iterable, List, Optional

from .. import contract as ifc
from . import cdr
from .cdr_fixed import leading_stamp

FIRST = 30_000  # messages kept from the start of each stream (60 s at 500 Hz)
LAST = 2000     # and from its end (the writers' DDS history: contract.DEPTH)
MOST_ASKED = 1000   # stamps asked for per stream and request


def sample_stamp(topic: str, data: bytes) -> Optional[int]:
    """Return the sample stamp (ns) of a per-sample stream's message, or None if not one."""
    if topic == ifc.OBSERVER:
        if len(data) == ifc.OBSERVER_WIRE.size:   # the nodes' layout: the stamp ends it
            sec, nanosec = struct.unpack_from('<2d', data, len(data) - 16)
            return int(sec) * 1_000_000_000 + int(nanosec)
        try:   # another writer's (a replay of an older log): decoded
            dims, _, values = cdr.decode_float64_array(data)
            return ifc.unpack_observer(dims[0][0] if dims else '', values)[0]
        except (cdr.CdrError, ifc.ContractError):
            return None
    return leading_stamp(data)


class KeptSamples:
    """A writer's messages of its per-sample streams, kept to be sent again on request."""

    def __init__(self, first: int = FIRST, last: int = LAST):
        self.first, self.last = first, last
        self.start: Dict[str, dict] = {}
        self.end: Dict[str, deque] = {}

    def keep(self, topic: str, stamp: int, message) -> None:
        start = self.start.setdefault(topic, {})
        if len(start) < self.first:
            start.setdefault(stamp, message)
        else:
            self.end.setdefault(topic, deque(maxlen=self.last)).append((stamp, message))

    def find(self, topic: str, stamps: Iterable[int]) -> List[tuple]:
        """Return [(stamp, message)] of the asked stamps this writer still holds, in order."""
        held = dict(self.end.get(topic, ()))
        held.update(self.start.get(topic, {}))
        return [(stamp, held[stamp]) for stamp in sorted(set(stamps)) if stamp in held]


def missing_stamps(held: set, first_sample: int, samples: int, period_ns: int) -> List[int]:
    """Return the stamps (ns) of samples first_sample..samples-1 not held (MOST_ASKED at most)."""
    out = []
    for k in range(first_sample, samples):
        stamp = k * period_ns
        if stamp not in held:
            out.append(stamp)
            if len(out) == MOST_ASKED:
                break
    return out


def request_text(missing: Dict[str, List[int]]) -> str:
    """Return the request's text (std_msgs/String): {topic: [stamp ns, ...]} as JSON."""
    return json.dumps({topic: list(map(int, stamps)) for topic, stamps in missing.items()
                       if stamps}, separators=(',', ':'))


def parse_request(text: str) -> Dict[str, List[int]]:
    """Read a request; ContractError if it is not {topic: [stamps]} of per-sample topics."""
    try:
        value = json.loads(text)
        if not isinstance(value, dict):
            raise ValueError('not an object')
        return {str(topic): [int(s) for s in stamps] for topic, stamps in value.items()}
    except (ValueError, TypeError) as exc:
        raise ifc.ContractError(f'{ifc.RECORDER_MISSING}: not {{topic: [stamps]}}: {exc}') \
            from None
