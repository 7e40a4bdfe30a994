"""What the recorder missed, asked for again: the kept samples and the request (no ROS)."""
import numpy as np
import pytest

from fwfr_takeoff.core import contract as ifc
from fwfr_takeoff.core.logs import cdr
from fwfr_takeoff.core.logs import recovery as rc

pytestmark = pytest.mark.unit


def test_a_writer_keeps_the_start_and_the_end_of_each_stream():
    kept = rc.KeptSamples(first=3, last=2)
    for k in range(10):
        kept.keep('/a', k, f'a{k}')
    kept.keep('/b', 0, 'b0')
    assert kept.find('/a', [9, 0, 5, 8, 2, 3]) == [(0, 'a0'), (2, 'a2'), (8, 'a8'), (9, 'a9')]
    assert kept.find('/b', [0, 1]) == [(0, 'b0')] and kept.find('/c', [0]) == []


def test_the_missing_samples_are_named_from_the_first_on():
    held = {0, 2_000_000, 6_000_000}
    assert rc.missing_stamps(held, 0, 5, 2_000_000) == [4_000_000, 8_000_000]
    assert rc.missing_stamps(held, 3, 5, 2_000_000) == [8_000_000]
    assert len(rc.missing_stamps(set(), 0, 10 ** 6, 2_000_000)) == rc.MOST_ASKED


def test_a_request_reads_back_and_bad_text_is_a_contract_error():
    text = rc.request_text({ifc.OBSERVER: [0, 2_000_000], ifc.REFERENCE: []})
    assert rc.parse_request(text) == {ifc.OBSERVER: [0, 2_000_000]}
    for bad in ('[1, 2]', '{"/a": ["x"]}', 'not json'):
        with pytest.raises(ifc.ContractError):
            rc.parse_request(bad)


def test_each_stream_says_its_sample_stamp():
    stamp = 1_234_000_000
    observer = ifc.OBSERVER_WIRE.pack(ifc.pack_observer(stamp, np.arange(5.0))[1])
    assert rc.sample_stamp(ifc.OBSERVER, observer) == stamp
    # an observer message of another writer's layout is decoded
    other = cdr.encode_float64_array(ifc.pack_observer(stamp, np.arange(5.0))[1],
                                     [(ifc.OBSERVER_LABEL, 7, 1)])
    assert rc.sample_stamp(ifc.OBSERVER, other) == stamp
    state = ifc.joint_states_layout(3).pack(stamp, np.zeros(3), np.zeros(3), np.zeros(3))
    assert rc.sample_stamp(ifc.JOINT_STATES, state) == stamp
    assert rc.sample_stamp(ifc.OBSERVER, b'\x00\x01') is None
