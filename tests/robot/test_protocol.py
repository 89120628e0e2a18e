"""Robot line protocol codec: round trips, garbage rejected with typed errors, framing."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.geometry import Pose
from services.robot import protocol as rp

# Values the console really sends: the workspace is a metre or so, angles +-360 deg.
coord = st.floats(min_value=-5000, max_value=5000, allow_nan=False, allow_infinity=False)
angle = st.floats(min_value=-360, max_value=360, allow_nan=False, allow_infinity=False)
speed = st.floats(min_value=0.001, max_value=5000, allow_nan=False, allow_infinity=False)
ids = st.integers(min_value=1, max_value=rp.MAX_ID)
poses = st.builds(Pose, coord, coord, coord, angle, angle, angle)
# ERR text: printable ASCII, one line.
err_text = st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=60)


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= 0.0005 + 1e-9 * abs(a)  # 3 decimals on the wire


@given(ids, poses, speed)
def test_movel_round_trip(rid, pose, v):
    line = rp.encode_request(rp.MoveL(rid, pose, v))
    assert line.endswith(b"\n") and line.count(b"\n") == 1
    back = rp.decode_request(line)
    assert isinstance(back, rp.MoveL) and back.id == rid
    assert all(_close(a, b) for a, b in zip(back.pose.as_tuple(), pose.as_tuple(), strict=True))
    # a speed may round to 0.000 on the wire only if it was below half a unit of the last digit
    assert _close(back.speed, v)


@given(ids, st.sampled_from([rp.GetPose, rp.Stop, rp.Ping]))
def test_simple_requests_round_trip(rid, cls):
    assert rp.decode_request(rp.encode_request(cls(rid))) == cls(rid)


@given(st.integers(0, rp.MAX_ID), st.lists(coord, max_size=7))
def test_ok_round_trip(rid, values):
    back = rp.decode_reply(rp.encode_reply(rp.Ok(rid, tuple(values))))
    assert isinstance(back, rp.Ok) and back.id == rid
    assert all(_close(a, b) for a, b in zip(back.values, values, strict=True))


@given(st.integers(0, rp.MAX_ID))
def test_done_round_trip(rid):
    assert rp.decode_reply(rp.encode_reply(rp.Done(rid))) == rp.Done(rid)


@given(st.integers(0, rp.MAX_ID), st.sampled_from(list(rp.ErrorCode)), err_text)
def test_err_round_trip(rid, code, text):
    back = rp.decode_reply(rp.encode_reply(rp.Error(rid, code, text)))
    # the wire keeps the inner text; surrounding blanks are not significant
    assert back == rp.Error(rid, int(code), text.strip())


def test_known_lines():
    pose = Pose(450, 0, 400, 180, 0, 0)
    assert rp.encode_request(rp.MoveL(7, pose, 150)) == \
        b"7 MOVEL 450.000 0.000 400.000 180.000 0.000 0.000 150.000\n"
    assert rp.decode_reply(b"OK 3 1 2 3 4 5 6\r\n") == rp.Ok(3, (1, 2, 3, 4, 5, 6))
    assert rp.decode_reply(b"ERR 5 201 target outside the workspace") == \
        rp.Error(5, 201, "target outside the workspace")
    assert rp.decode_request(b"12 movel 1 2 3 4 5 6 7") == rp.MoveL(12, Pose(1, 2, 3, 4, 5, 6), 7)


@pytest.mark.parametrize("line, err", [
    (b"", rp.MalformedLine),
    (b"   ", rp.MalformedLine),
    (b"MOVEL 1 2 3", rp.MalformedLine),              # no id
    (b"0 PING", rp.BadArgument),                      # id 0 is reserved
    (b"-3 PING", rp.MalformedLine),
    (b"1 JUMP", rp.UnknownCommand),
    (b"1 MOVEL 1 2 3 4 5 6", rp.BadArgument),         # 6 numbers, not 7
    (b"1 MOVEL 1 2 3 4 5 6 nan", rp.BadArgument),
    (b"1 MOVEL 1 2 3 4 5 inf 10", rp.BadArgument),
    (b"1 MOVEL 1 2 3 4 5 6 -10", rp.BadArgument),     # negative speed
    (b"1 MOVEL 1 2 3 4 5 6 0", rp.BadArgument),
    (b"1 MOVEL 1_0 2 3 4 5 6 7", rp.BadArgument),     # Python literal, not a protocol number
    (b"1 MOVEL 0x10 2 3 4 5 6 7", rp.BadArgument),
    (b"1 PING extra", rp.BadArgument),
    (b"1 PI\x00NG", rp.MalformedLine),
    ("1 PÏNG".encode(), rp.MalformedLine),
    (b"99999999999 PING", rp.MalformedLine),          # id beyond 2**31 - 1
    (b"1 " + b"A" * 300, rp.LineTooLong),
])
def test_bad_requests_are_typed(line, err):
    with pytest.raises(err) as info:
        rp.decode_request(line)
    assert isinstance(info.value, rp.RobotProtocolError)
    assert info.value.line == line  # the error carries what arrived


@pytest.mark.parametrize("line, err", [
    (b"HELLO 1", rp.UnknownCommand),
    (b"OK", rp.MalformedLine),
    (b"OK x", rp.MalformedLine),
    (b"OK 1 abc", rp.BadArgument),
    (b"OK 1 nan", rp.BadArgument),
    (b"DONE 1 2", rp.MalformedLine),
    (b"ERR 1", rp.MalformedLine),
    (b"ERR 1 abcd oops", rp.MalformedLine),
    (b"ERR 1 1000 code too long", rp.MalformedLine),
])
def test_bad_replies_are_typed(line, err):
    with pytest.raises(err):
        rp.decode_reply(line)


def test_error_message_names_what_arrived():
    with pytest.raises(rp.UnknownCommand, match="JUMP"):
        rp.decode_request(b"1 JUMP 3")


@pytest.mark.parametrize("req", [
    rp.MoveL(1, Pose(0, 0, 0), -1.0),
    rp.MoveL(1, Pose(0, 0, 0), math.nan),
    rp.MoveL(1, Pose(0, 0, 0), math.inf),
    rp.MoveL(1, Pose(1e300, 0, 0), 10.0),    # would make a line the controller refuses
    rp.Ping(0),
    rp.Ping(-1),
    rp.Ping(rp.MAX_ID + 1),
])
def test_encoder_refuses_what_the_decoder_would(req):
    with pytest.raises(rp.BadArgument):
        rp.encode_request(req)


@pytest.mark.parametrize("rep", [
    rp.Error(1, 100, "two\nlines"),
    rp.Error(1, 100, "tab\tand bell\a"),
    rp.Error(1, 100, "naïve"),
    rp.Error(1, 1000, "code"),
    rp.Ok(1, (math.nan,)),
    rp.Ok(1, (1e300,) * 3),
])
def test_reply_encoder_refuses_unsendable(rep):
    with pytest.raises(rp.BadArgument):
        rp.encode_reply(rep)


def test_encode_rejects_non_messages():
    with pytest.raises(TypeError):
        rp.encode_request("1 PING")  # type: ignore[arg-type]


@settings(max_examples=300)
@given(st.binary(max_size=400))
def test_garbage_raises_only_protocol_errors(data):
    for decode in (rp.decode_request, rp.decode_reply):
        try:
            decode(data)
        except rp.RobotProtocolError:
            pass


@settings(max_examples=300)
@given(st.lists(st.sampled_from(["OK", "DONE", "ERR", "1", "-2", "1e5", "nan", "x", "MOVEL",
                                 "POSE", "3.5", "  ", "\t", "999", "0"]), max_size=10))
def test_token_soup_raises_only_protocol_errors(tokens):
    line = " ".join(tokens).encode()
    for decode in (rp.decode_request, rp.decode_reply):
        try:
            decode(line)
        except rp.RobotProtocolError:
            pass


# --- framing ------------------------------------------------------------------------------

line_text = st.text(alphabet=st.characters(min_codepoint=33, max_codepoint=126),
                    min_size=1, max_size=rp.MAX_LINE)


def _chunks(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    out, prev = [], 0
    for p in points + [len(data)]:
        out.append(data[prev:p])
        prev = p
    return out


def _run(framer: rp.LineFramer, chunks: list[bytes]) -> tuple[list[bytes], int]:
    lines, errors = [], 0
    for c in chunks:
        for item in framer.feed(c):
            if isinstance(item, rp.RobotProtocolError):
                assert isinstance(item, rp.LineTooLong)
                errors += 1
            else:
                lines.append(item)
    return lines, errors


@given(st.lists(line_text, max_size=8), st.lists(st.integers(0, 4000), max_size=12),
       st.booleans())
def test_framer_is_independent_of_chunking(texts, cuts, crlf):
    end = b"\r\n" if crlf else b"\n"
    data = b"".join(t.encode() + end for t in texts)
    lines, errors = _run(rp.LineFramer(), _chunks(data, cuts))
    assert errors == 0
    assert lines == [t.encode() for t in texts]


@given(st.lists(st.tuples(st.booleans(), line_text), max_size=6),
       st.lists(st.integers(0, 6000), max_size=12))
def test_over_long_lines_reported_once_then_skipped(items, cuts):
    end = b"\r\n"
    wire, want = b"", []
    for long_one, t in items:
        if long_one:
            wire += b"L" * (rp.MAX_LINE + 1 + len(t)) + end
        else:
            wire += t.encode() + end
            want.append(t.encode())
    lines, errors = _run(rp.LineFramer(), _chunks(wire, cuts))
    assert lines == want
    assert errors == sum(1 for long_one, _ in items if long_one)


def test_framer_keeps_partial_line_and_blank_lines_are_skipped():
    f = rp.LineFramer()
    assert f.feed(b"OK 1") == []
    assert f.feed(b"\r\n\r\n\nDONE") == [b"OK 1"]
    assert f.feed(b" 1\n") == [b"DONE 1"]
    f.feed(b"OK 2")
    f.clear()
    assert f.feed(b"\n") == []


def test_line_of_exactly_max_length_passes_through_framer_and_decoder():
    body = b"OK 1 " + b"1" * (rp.MAX_LINE - 5)
    assert len(body) == rp.MAX_LINE
    f = rp.LineFramer()
    # the CR arriving in its own chunk must not make the line 'too long'
    assert f.feed(body) == []
    assert f.feed(b"\r") == []
    assert f.feed(b"\n") == [body]
    assert rp.decode_reply(body + b"\r\n").id == 1
