"""Gripper NMEA-style codec: checksums, round trips, typed rejection, sentence framing."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.gripper import protocol as gp

seqs = st.integers(min_value=1, max_value=gp.MAX_SEQ)
forces = st.floats(min_value=0.01, max_value=gp.MAX_FORCE_N, allow_nan=False)
openings = st.floats(min_value=0, max_value=120, allow_nan=False)
kinds = st.sampled_from(["OPEN", "CLOSE", "STATUS", "STOP"])
nak_text = st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126,
                                          blacklist_characters="$*"), max_size=40)


def _close2(a: float, b: float) -> bool:
    return abs(a - b) <= 0.005 + 1e-12  # two decimals on the wire


def test_checksum_known_vectors():
    # by hand: S^T = 0x53^0x54 = 0x07, ^A(0x41) = 0x46, ^T = 0x12, ^U = 0x47, ^S = 0x14,
    # ^,(0x2C) = 0x38, ^1(0x31) = 0x09
    assert gp.checksum(b"STATUS,1") == 0x09
    # O^P = 0x1F, ^E = 0x5A, ^N = 0x14, ^, = 0x38, ^1 = 0x09 (same as STATUS,1 by chance)
    assert gp.checksum(b"OPEN,1") == 0x09
    assert gp.checksum(b"") == 0
    # two published NMEA 0183 example sentences
    assert gp.checksum(b"GPGLL,5300.97914,N,00259.98174,E,125926,A") == 0x28
    assert gp.checksum(b"GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,") == 0x47
    assert gp.encode(gp.QueryStatus(1)) == b"$STATUS,1*09\r\n"
    assert gp.encode(gp.Open(1)) == b"$OPEN,1*09\r\n"


def test_known_sentences():
    assert gp.encode(gp.Close(7, 8.0)) == b"$CLOSE,7,8.00*" + \
        f"{gp.checksum(b'CLOSE,7,8.00'):02X}".encode() + b"\r\n"
    body = b"STA,3,12.50,7.90,1,0,HOLDING"
    line = b"$" + body + b"*" + f"{gp.checksum(body):02X}".encode()
    assert gp.decode_reply(line) == gp.Status(3, 12.5, 7.9, True, 0, "HOLDING")
    # lower-case hex digits are accepted from the device
    assert gp.decode_command(b"$STATUS,2*0a") == gp.QueryStatus(2)


@given(seqs, st.sampled_from([gp.Open, gp.QueryStatus, gp.StopFingers]))
def test_plain_commands_round_trip(seq, cls):
    assert gp.decode_command(gp.encode(cls(seq))) == cls(seq)


@given(seqs, forces)
def test_close_round_trip(seq, force):
    back = gp.decode_command(gp.encode(gp.Close(seq, force)))
    assert isinstance(back, gp.Close) and back.seq == seq
    assert _close2(back.force_n, force)


@given(seqs, kinds, st.booleans())
def test_ack_and_done_round_trip(seq, kind, ack):
    cls = gp.Ack if ack else gp.MotionDone
    assert gp.decode_reply(gp.encode(cls(seq, kind))) == cls(seq, kind)


@given(st.integers(0, gp.MAX_SEQ), openings, st.floats(0, 60), st.booleans(),
       st.sampled_from(list(gp.Fault)), st.sampled_from(gp.STATES))
def test_status_round_trip(seq, opening, force, held, fault, state):
    back = gp.decode_reply(gp.encode(gp.Status(seq, opening, force, held, fault, state)))
    assert isinstance(back, gp.Status)
    assert (back.seq, back.held, back.fault, back.state) == (seq, held, int(fault), state)
    assert _close2(back.opening_mm, opening) and _close2(back.force_n, force)


@given(st.integers(0, gp.MAX_SEQ), st.sampled_from(list(gp.NakCode)), nak_text)
def test_nak_round_trip(seq, code, text):
    back = gp.decode_reply(gp.encode(gp.Nak(seq, code, text)))
    # commas would split the field: the encoder writes them as ';'
    assert back == gp.Nak(seq, int(code), text.replace(",", ";"))


@pytest.mark.parametrize("msg", [
    gp.Close(1, 0.0), gp.Close(1, -1.0), gp.Close(1, 40.5), gp.Close(1, math.nan),
    gp.Close(1, math.inf), gp.Open(-1), gp.Open(gp.MAX_SEQ + 1),
    gp.Ack(1, "JUMP"), gp.Status(1, math.nan, 0, False, 0, "OPEN"),
    gp.Status(1, 1, 0, False, 0, "DANCING"), gp.Status(1, 1e70, 0, False, 0, "OPEN"),
    gp.Status(1, 1, 0, False, -1, "OPEN"), gp.Nak(1, -5, "x"),
    gp.Nak(1, 11, "naïve"), gp.Nak(1, 11, "a*b"), gp.Nak(1, 11, "bell\a"),
    gp.Nak(1, 11, "x" * 90),
])
def test_encoder_refuses_unsendable(msg):
    with pytest.raises(gp.GripperProtocolError):
        gp.encode(msg)


def test_encode_rejects_non_messages():
    with pytest.raises(TypeError):
        gp.encode("$OPEN,1*09")  # type: ignore[arg-type]


def _sentence(body: bytes, hh: str | None = None) -> bytes:
    return b"$" + body + b"*" + (hh or f"{gp.checksum(body):02X}").encode()


@pytest.mark.parametrize("sentence, err", [
    (b"", gp.MalformedSentence),
    (b"OPEN,1*29", gp.MalformedSentence),                 # no '$'
    (b"$OPEN,1", gp.MalformedSentence),                   # truncated: no checksum
    (b"$OPEN,1*2", gp.MalformedSentence),
    (b"$OPEN,1*ZZ", gp.MalformedSentence),
    (b"$OPEN,1* F", gp.MalformedSentence),                # int(' F', 16) would pass
    (b"$OPEN,1*-1", gp.MalformedSentence),
    (b"$OPEN,1*28", gp.ChecksumError),
    (_sentence(b"OPEN"), gp.MalformedSentence),           # no seq
    (_sentence(b"OPEN,x"), gp.BadField),
    (_sentence(b"OPEN,70000"), gp.BadField),
    (_sentence(b"OPEN,1,2"), gp.BadField),
    (_sentence(b"JUMP,1"), gp.UnknownSentence),
    (_sentence(b"CLOSE,1"), gp.BadField),
    (_sentence(b"CLOSE,1,abc"), gp.BadField),
    (_sentence(b"CLOSE,1,1_0"), gp.BadField),             # Python literal, not a number
    (_sentence(b"CLOSE,1,nan"), gp.BadField),
    (_sentence(b"CLOSE,1,99"), gp.BadField),
    (_sentence(b"CLOSE,1,0"), gp.BadField),
    (_sentence(b"OP*EN,1"), gp.MalformedSentence),        # '*' inside the body
    (_sentence(b"OPEN,1\x01"), gp.MalformedSentence),
    (_sentence(b"OPEN," + b"1" * 90), gp.SentenceTooLong),
])
def test_bad_commands_are_typed(sentence, err):
    with pytest.raises(err) as info:
        gp.decode_command(sentence)
    assert info.value.sentence == sentence


@pytest.mark.parametrize("body, err", [
    (b"ACK,1", gp.BadField),
    (b"ACK,1,JUMP", gp.BadField),
    (b"DONE,1,OPEN,2", gp.BadField),
    (b"STA,1,1,2,1,0", gp.BadField),
    (b"STA,1,1,2,2,0,OPEN", gp.BadField),
    (b"STA,1,1,2,1,x,OPEN", gp.BadField),
    (b"STA,1,1,2,1,0,DANCING", gp.BadField),
    (b"STA,1,inf,2,1,0,OPEN", gp.BadField),
    (b"NAK,1", gp.BadField),
    (b"NAK,1,x,text", gp.BadField),
    (b"HELLO,1", gp.UnknownSentence),
])
def test_bad_replies_are_typed(body, err):
    with pytest.raises(err, match=body[:3].decode()):
        gp.decode_reply(_sentence(body))


@settings(max_examples=300)
@given(st.binary(max_size=120))
def test_garbage_raises_only_protocol_errors(data):
    for decode in (gp.decode_command, gp.decode_reply):
        try:
            decode(data)
        except gp.GripperProtocolError:
            pass


@settings(max_examples=300)
@given(st.lists(st.sampled_from(["STA", "ACK", "NAK", "DONE", "CLOSE", "OPEN", "1", "-1",
                                 "0", "x", "nan", "2.5", "", "HOLDING", "1e3", "99999"]),
                min_size=1, max_size=8))
def test_well_checksummed_field_soup_raises_only_protocol_errors(fields):
    s = _sentence(",".join(fields).encode())
    for decode in (gp.decode_command, gp.decode_reply):
        try:
            decode(s)
        except gp.GripperProtocolError:
            pass


# --- framing ------------------------------------------------------------------------------

def _chunks(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    out, prev = [], 0
    for p in points + [len(data)]:
        out.append(data[prev:p])
        prev = p
    return out


def _run(chunks: list[bytes]) -> tuple[list[bytes], list[gp.GripperProtocolError]]:
    f = gp.SentenceFramer()
    lines, errors = [], []
    for c in chunks:
        for item in f.feed(c):
            (errors if isinstance(item, gp.GripperProtocolError) else lines).append(item)
    return lines, errors


replies = st.one_of(
    st.builds(gp.Ack, seqs, kinds),
    st.builds(gp.MotionDone, seqs, kinds),
    st.builds(gp.Status, seqs, openings, forces, st.booleans(), st.just(0),
              st.sampled_from(gp.STATES)),
    st.builds(gp.Nak, seqs, st.sampled_from(list(gp.NakCode)), nak_text),
)


@given(st.lists(replies, max_size=8), st.lists(st.integers(0, 1000), max_size=15))
def test_framer_is_independent_of_chunking(msgs, cuts):
    wire = b"".join(gp.encode(m) for m in msgs)
    lines, errors = _run(_chunks(wire, cuts))
    assert errors == []
    assert [gp.decode_reply(s) for s in lines] == [gp.decode_reply(gp.encode(m)) for m in msgs]


noise = st.binary(max_size=30).map(lambda b: b.replace(b"$", b"#"))


@given(st.lists(st.tuples(noise, replies), max_size=6), st.lists(st.integers(0, 1000), max_size=15))
def test_noise_before_dollar_is_reported_and_sentences_survive(items, cuts):
    wire = b"".join(n + gp.encode(m) for n, m in items)
    whole = _run([wire])
    split = _run(_chunks(wire, cuts))
    assert [gp.decode_reply(s) for s in whole[0]] == [gp.decode_reply(gp.encode(m))
                                                      for _, m in items]
    # the same errors, whatever the chunking
    assert split[0] == whole[0]
    assert [str(e) for e in split[1]] == [str(e) for e in whole[1]]
    assert all(isinstance(e, gp.MalformedSentence) for e in whole[1])
    # noise that is not blank is never dropped silently
    dirty = sum(1 for n, _ in items if n.strip(b" \t\r\n"))
    assert len(whole[1]) >= dirty


@given(st.lists(st.integers(0, 1000), max_size=10))
def test_truncated_and_over_long_sentences(cuts):
    good = gp.encode(gp.Ack(5, "OPEN"))
    wire = (b"$STA,1,12.0" + good                      # cut off by the next '$'
            + b"$STA," + b"9" * 200 + b"\r\n" + good    # never terminated in time
            + b"$STA,2,1.0\r\n" + good)                 # terminated without its checksum
    lines, errors = _run(_chunks(wire, cuts))
    assert [type(e) for e in errors] == [gp.MalformedSentence, gp.SentenceTooLong]
    assert "truncated" in str(errors[0])
    assert lines == [good[:-2], good[:-2], b"$STA,2,1.0", good[:-2]]
    with pytest.raises(gp.MalformedSentence):
        gp.decode_reply(lines[2])


def test_exact_length_sentence_with_cr_in_own_chunk():
    body = b"NAK,1,11," + b"x" * (gp.MAX_SENTENCE - 15)
    s = _sentence(body)
    assert len(s) + 2 == gp.MAX_SENTENCE
    lines, errors = _run([s, b"\r", b"\n"])
    assert errors == [] and lines == [s]
    assert gp.decode_reply(lines[0]).code == 11


@settings(max_examples=200)
@given(st.binary(max_size=600), st.lists(st.integers(0, 600), max_size=10))
def test_framer_consumes_any_bytes(data, cuts):
    lines, errors = _run(_chunks(data, cuts))
    for s in lines:  # every line handed on is bounded and can be decoded or rejected
        assert len(s) <= gp.MAX_SENTENCE
        try:
            gp.decode_reply(s)
        except gp.GripperProtocolError:
            pass
