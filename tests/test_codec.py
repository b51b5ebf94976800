"""The wire codec: round trips, and every kind of bad input is a counted CodecError."""

import math

import msgpack
import pytest

from mesh import PROTOCOL_VERSION
from mesh.codec import MAX_MESSAGE_BYTES, CodecError, Rejections, decode, encode, to_dict
from mesh.messages import Cmd, Heartbeat, Mission, Obs, Status, Telemetry, Truth


def hb(**kw):
    base = dict(id=3, seq=7, t=1700000000.5, x=1.0, y=2.0, vx=0.1, vy=-0.2, heading=0.3)
    base.update(kw)
    return Heartbeat(**base)


CBBA = {"ids": [0, 4], "y": [91.5, 2.0], "z": [3, -1], "sa": [1, 3], "st": [1.7e9, 1.7e9 + 1],
        "tasks": [[0, 1.0, 2.0, 1.0], [4, 3.0, 1.0, 0.5, "lift", 2.0, 40.0]], "b": [0],
        "done": []}


def raw(d):
    return msgpack.packb(d, use_bin_type=True)


def good_dict():
    return {"v": PROTOCOL_VERSION, "k": "hb", "id": 3, "seq": 7, "t": 1.0, "x": 1.0, "y": 2.0, "vx": 0.0,
            "vy": 0.0, "heading": 0.0}


def test_round_trip_every_kind():
    msgs = [hb(ext={"cbba": CBBA, "map": b"\x00\x01"}),
            Obs(id=1, seq=2, t=3.0, sim_t=0.5, x=1, y=2, vx=0, vy=0, scan=[1.0] * 8,
                scan_range=4.0, n=12),
            Cmd(id=1, seq=2, t=3.0, vx=0.5, vy=0.0),
            Mission(id=0, mode="goto", arena=[20.0, 12.0], obstacles=[[[0, 0], [1, 0], [1, 1]]],
                    goal=[1.0, 2.0], radius=0.25, vmax=1.0),
            Status(id=2, seq=1, t=1.0, neighbours=[1, 3], rejected={"malformed": 2},
                   lat_ms=[0.5, 0.7], heading=0.1),
            Truth(seq=1, t=1.0, sim_t=0.05, ids=[0, 1], x=[0.0, 1.0], y=[0.0, 1.0],
                  vx=[0.0, 0.0], vy=[0.0, 0.0])]
    for m in msgs:
        back = decode(encode(m))
        assert type(back) is type(m)
        assert to_dict(back) == to_dict(m)          # ints in float fields come back as floats
        assert encode(decode(encode(back))) == encode(back)


@pytest.mark.parametrize("data,reason", [
    (b"\xc1\xc1\xc1", "malformed"),                       # never-used msgpack byte
    (b"", "malformed"),
    (raw([1, 2, 3]), "malformed"),                         # not a map
    (raw({**good_dict(), "v": 99}), "version"),
    (raw({**good_dict(), "k": "nope"}), "kind"),
    (raw({**good_dict(), "extra": 1}), "schema"),
    (raw({k: v for k, v in good_dict().items() if k != "x"}), "schema"),
    (raw({**good_dict(), "x": "1.0"}), "type"),
    (raw({**good_dict(), "id": 1.5}), "type"),
    (raw({**good_dict(), "id": True}), "type"),
    (raw({**good_dict(), "x": float("nan")}), "nonfinite"),
    (raw({**good_dict(), "x": float("inf")}), "nonfinite"),
    (raw({**good_dict(), "x": 1e300}), "range"),
    (raw({**good_dict(), "id": -1}), "range"),
    (raw({**good_dict(), "seq": 2**63}), "range"),
    (raw({**good_dict(), "ext": {"cbba": {**CBBA, "y": [1.0, float("nan")]}}}), "nonfinite"),
    (raw({**good_dict(), "ext": {"cbba": {**CBBA, "st": [1.0, float("-inf")]}}}), "nonfinite"),
    (raw({**good_dict(), "ext": {"cbba": {**CBBA, "z": [3, 5000]}}}), "range"),
    (raw({**good_dict(), "ext": {"cbba": {**CBBA, "y": [1.0]}}}), "schema"),   # not aligned
    (raw({**good_dict(), "ext": {"cbba": {**CBBA, "a": 1}}}), "schema"),
    (raw({**good_dict(), "ext": {"cbba": {**CBBA, "tasks": [[1, 2]]}}}), "type"),
    (raw({**good_dict(), "ext": {"cbba": {**CBBA, "tasks": [[1, 2.0, 3.0, 1.0, "x"]]}}}),
     "type"),
    (raw({**good_dict(), "ext": {"cbba": {**CBBA, "b": ["x"]}}}), "type"),
    (raw({**good_dict(), "ext": {"dsp": {"tgt": [1.0, 2.0]}}}), "type"),     # [x, y, task]
    (raw({**good_dict(), "ext": {"dsp": {"k": [[1, 2.0, 3.0, 1.0, math.inf]]}}}), "nonfinite"),
    (raw({**good_dict(), "ext": {"blob": b"\x00"}}), "schema"),     # ext keys are declared
    (raw({**good_dict(), "ext": {"map": 3}}), "type"),
    (raw({**good_dict(), "ext": {1: 2}}), "malformed"),   # non-string map key
    (b"\x00" * (MAX_MESSAGE_BYTES + 1), "oversize"),
    ("not bytes", "type"),
])
def test_rejects_bad_input(data, reason):
    with pytest.raises(CodecError) as e:
        decode(data)
    assert e.value.reason == reason


def tel(**ext):
    return encode(Telemetry(seq=1, t=1.0, sim_t=0.5, order=0.9, degree=3.0, deliveries=4,
                            alive=3, rtf=1.0, ext=ext))


def obs(**ext):
    return encode(Obs(id=1, seq=2, t=3.0, sim_t=0.5, x=1, y=2, vx=0, vy=0, scan=[1.0] * 8,
                      scan_range=4.0, n=12, ext=ext))


def status(**ext):
    return encode(Status(id=2, seq=1, t=1.0, neighbours=[1, 3], rejected={"malformed": 2},
                         lat_ms=[0.5], heading=0.1, ext=ext))


@pytest.mark.parametrize("data,reason", [
    (tel(a=[[[[[[[1]]]]]]]), "range"),                       # free maps: bounded depth
    (tel(a={"b": float("nan")}), "nonfinite"),
    (tel(a=2**60), "range"),
    (tel(a="x" * 5000), "range"),
    (tel(**{"k" * 65: 1}), "type"),
    (obs(tasks=[[0, 1.0, 2.0, 1.0, "lift"]]), "type"),       # a capability needs its weight
    (obs(tasks=[[0, 1.0, 2.0, 1.0, "lift", -1.0]]), "range"),
    (obs(tasks=[[0, 1.0, 2.0, 1.0, "", 0.0, math.nan]]), "nonfinite"),
    (obs(tasks=[[0, 1.0, 2.0, 1.0, None, None]]), "type"),
    (obs(central=[1.0, 2.0]), "range"),
    (obs(extra=1), "schema"),
    (status(orca={"decisions": 1.5}), "type"),
    (status(orca={"bogus": 1}), "schema"),
    (status(map={"self": "not bytes"}), "type"),
    (status(dropped=[[1, 2.0, 3]]), "type"),
    (status(phase=None), "type"),
])
def test_rejects_bad_payloads_by_the_field_that_is_wrong(data, reason):
    with pytest.raises(CodecError) as e:
        decode(data)
    assert e.value.reason == reason, e.value.detail


def test_payloads_keep_the_shape_their_readers_use():
    """Payloads come back as the maps and lists that were sent, a task of each length as it
    was (numbers as their declared type: an int where a float is declared reads as a
    float)."""
    tasks = [[0, 1.0, 2.0, 1.0], [1, 1, 2, 1, "lift", 2], [2, 1.0, 2.0, 1.0, "", 0.0, 9.5]]
    o = decode(obs(tasks=tasks, mission_t=3.5))
    assert o.ext == {"tasks": tasks, "mission_t": 3.5} and isinstance(o.ext, dict)
    assert [type(v) for v in o.ext["tasks"][1]] == [int, float, float, float, str, float]
    assert all(type(t) is not tuple and isinstance(t, list) for t in o.ext["tasks"])
    h = decode(encode(hb(ext={"cbba": CBBA, "dsp": {"tgt": [1.0, 2.0, -1], "d": [3]}})))
    assert h.ext == {"cbba": CBBA, "dsp": {"tgt": [1.0, 2.0, -1], "d": [3]}}
    assert isinstance(h.ext["cbba"], dict) and isinstance(h.ext["dsp"], dict)


def test_unknown_sender_id_and_kind_restriction():
    data = encode(hb(id=40))
    assert decode(data, max_id=41).id == 40
    with pytest.raises(CodecError) as e:
        decode(data, max_id=12)
    assert e.value.reason == "unknown_id"
    with pytest.raises(CodecError) as e:
        decode(data, expect=Cmd)
    assert e.value.reason == "kind"


def test_random_bytes_never_escape_as_other_errors():
    import random
    rnd = random.Random(1)
    good = encode(hb(ext={"cbba": CBBA}))
    for _ in range(5000):
        b = bytearray(good)
        for _ in range(rnd.randint(1, 6)):
            b[rnd.randrange(len(b))] = rnd.randrange(256)
        try:
            m = decode(bytes(b))
        except CodecError:
            continue
        for f in ("t", "x", "y", "vx", "vy", "heading"):
            assert math.isfinite(getattr(m, f))


def test_rejections_count_by_reason():
    r = Rejections("test")
    for data in (b"\xc1", raw({**good_dict(), "v": PROTOCOL_VERSION + 1}), b"\xc1"):
        try:
            decode(data)
        except CodecError as e:
            r.reject(e)
    r.add("spoofed")
    assert r.snapshot() == {"malformed": 2, "version": 1, "spoofed": 1}
    assert r.total == 4


def test_encode_takes_the_number_types_msgpack_took():
    """numpy's float64 (a float subclass, as arrays hand them out) goes out as a float, as
    msgpack packed it; types msgpack refused are still refused (TypeError)."""
    import numpy as np
    m = decode(encode(Cmd(id=1, seq=2, t=np.float64(3.0), vx=np.float64(0.5), vy=0.0)))
    assert (m.t, m.vx) == (3.0, 0.5) and type(m.vx) is float
    with pytest.raises(TypeError):
        encode(Cmd(id=np.int64(1), seq=2, t=3.0, vx=0.5, vy=0.0))
