"""The recorder's JSON of a message, fast path against the exact one, and the radio lags the
summary keeps by second (pure: no processes)."""

from __future__ import annotations

import json
import math
import struct

import msgpack
import pytest

from mesh.codec import encode
from mesh.messages import Heartbeat
from recorder.scene import heard_pairs
from recorder.wire import _dumps, _jsonable, fields_json, structural_decode
from world.radiolink import SETTLED_AFTER_S, Lags


def _raw(d: dict) -> bytes:
    return msgpack.packb(d, use_bin_type=True)


def test_fast_json_reads_back_as_the_exact_encoder_writes():
    data = encode(Heartbeat(id=3, seq=7, t=1.25, x=1e-5, y=-2.5, vx=0.1, vy=1e300,
                            heading=math.pi, ext={"name": "é", "n": [1, 2, 3]}))
    cls, f = structural_decode(data)
    fast = fields_json(cls, f, {"agent": 3}, data)
    exact = fields_json(cls, f, {"agent": 3})
    assert json.loads(fast) == json.loads(exact) == json.loads(_dumps({"k": cls.KIND, **f,
                                                                       "agent": 3}))


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_a_non_finite_value_is_refused_on_either_path(bad):
    data = encode(Heartbeat(id=1, seq=1, t=1.0, x=0.0, y=0.0, vx=0.0, vy=0.0, heading=0.0))
    cls, f = structural_decode(data)
    f = {**f, "ext": {"v": bad}}
    raw = _raw({"v": 1, "ext": {"v": bad}})
    for r in (raw, None):
        with pytest.raises(ValueError):
            fields_json(cls, f, None, r)
    f32 = b"\xca" + struct.pack(">f", bad)          # a float32 non-finite is caught too
    with pytest.raises(ValueError):
        fields_json(cls, f, None, f32)


def test_bytes_take_the_exact_path_and_keep_their_base64_form():
    data = encode(Heartbeat(id=1, seq=1, t=1.0, x=0.0, y=0.0, vx=0.0, vy=0.0, heading=0.0))
    cls, f = structural_decode(data)
    f = {**f, "ext": {"blob": b"\x00\x01\xff"}}
    out = json.loads(fields_json(cls, f, None, data))
    assert out["ext"]["blob"] == _jsonable({"b": b"\x00\x01\xff"})["b"]


def test_heard_pairs_by_codes_match_the_pairwise_set():
    srcs, dsts = [[0, 5, 5, 2, 7], [3, -1]], [[5, 0, 2, 2, 1], [4, 9]]
    want = sorted({(min(a, b), max(a, b)) for s, d in zip(srcs, dsts)
                   for a, b in zip(s, d) if a != b})
    assert heard_pairs(srcs, dsts) == want
    assert heard_pairs([[1, 1]], [[1, 1]]) == []


def test_lags_tell_the_start_from_the_settled_run():
    lags = Lags()
    for s in range(10):
        lags.add(s + 0.5, [90.0 if s < 3 else 20.0] * 100)
    assert len(lags.all) == 1000
    settled = lags.settled()
    assert len(settled) == 100 * (10 - int(SETTLED_AFTER_S)) and set(settled) == {20.0}
    series = lags.series()
    assert [row[0] for row in series] == list(range(10))
    assert series[0][1:] == [100, 90.0, 90.0] and series[-1][3] == 20.0
