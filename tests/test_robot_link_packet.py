"""The packet format (comanip.link.packet) against bytes built here by hand from the table of offsets, the checks
in their order, and the sequence bookkeeping (serial arithmetic on 32 bits, the wrap included)."""

from __future__ import annotations

import zlib

import numpy as np
import pytest

from comanip.exceptions import ComanipError
from comanip.link.packet import (
    COMMAND,
    MEASUREMENT,
    NO_ECHO,
    LinkJointMismatch,
    LinkVersionMismatch,
    Outcome,
    PacketReader,
    PacketWriter,
    SequenceCounter,
    packet_size,
)


def u16(x: int) -> bytes:
    return x.to_bytes(2, "little")


def u32(x: int) -> bytes:
    return x.to_bytes(4, "little")


def f64(x: float) -> bytes:
    return np.array([x], dtype="<f8").tobytes()


def hand_packet(kind: int, flags: int, joints: int, seq: int, time: float, echo_seq: int, echo_time: float,
                hold: float, payload: list[float], *, version: int = 1, magic: bytes = b"CMNP") -> bytes:
    """A packet from the format's table: offset 0 magic, 4 version, 6 kind, 7 flags, 8 joints, 10 reserved,
    12 seq, 16 time, 24 echo_seq, 28 reserved, 32 echo_time, 40 hold, 48 payload, then the CRC-32 of it all."""
    body = (magic + u16(version) + bytes([kind, flags]) + u16(joints) + u16(0) + u32(seq) + f64(time)
            + u32(echo_seq) + u32(0) + f64(echo_time) + f64(hold) + b"".join(f64(x) for x in payload))
    return body + u32(zlib.crc32(body))


def receive(reader: PacketReader, data: bytes) -> Outcome:
    reader.buffer[: len(data)] = data
    return reader.check(len(data))


def test_crc_is_ieee_802_3() -> None:
    assert zlib.crc32(b"123456789") == 0xCBF43926  # the standard check value of CRC-32 (IEEE 802.3)


def test_sizes() -> None:
    assert packet_size(MEASUREMENT, 2) == 52 + 8 * 6 == 100
    assert packet_size(COMMAND, 1) == 60


def test_writer_gives_the_hand_built_bytes() -> None:
    w = PacketWriter(MEASUREMENT, 2)
    w.payload[:] = [0.1, -0.2, 0.3, 0.4, 5.0, -6.0]
    got = bytes(w.encode(0b1001, 12.5, 41, 3.25, 2e-4))
    assert got == hand_packet(MEASUREMENT, 0b1001, 2, 0, 12.5, 41, 3.25, 2e-4, [0.1, -0.2, 0.3, 0.4, 5.0, -6.0])
    c = PacketWriter(COMMAND, 1)
    c.payload[:] = [7.5]
    c.encode(1, 1.0)
    assert bytes(c.encode(0, 2.0)) == hand_packet(COMMAND, 0, 1, 1, 2.0, NO_ECHO, 0.0, 0.0, [7.5])  # seq 1


def test_writer_seq_wraps() -> None:
    w = PacketWriter(COMMAND, 1)
    w.seq = 0xFFFFFFFF
    w.encode(0, 0.0)
    assert w.seq == 0


def test_reader_decodes_the_hand_built_bytes() -> None:
    r = PacketReader(COMMAND, 2)
    assert receive(r, hand_packet(COMMAND, 1, 2, 9, 4.5, 77, 4.25, 1e-4, [1.5, -2.5])) == Outcome.ACCEPTED
    assert (r.flags, r.seq, r.time, r.echo_seq, r.echo_time, r.hold) == (1, 9, 4.5, 77, 4.25, 1e-4)
    assert r.payload.tolist() == [1.5, -2.5]


@pytest.mark.parametrize("data", [
    b"",
    b"CMNP",  # shorter than 52 bytes
    hand_packet(COMMAND, 0, 1, 0, 0.0, 0, 0.0, 0.0, [1.0], magic=b"XXXX"),  # foreign
    b"GET / HTTP/1.1\r\nHost: robot\r\n\r\n" + bytes(40),
    hand_packet(MEASUREMENT, 0, 1, 0, 0.0, 0, 0.0, 0.0, [0.0] * 4),  # the other kind
    hand_packet(COMMAND, 0, 1, 0, 0.0, 0, 0.0, 0.0, [1.0])[:-1],  # truncated
    hand_packet(COMMAND, 0, 1, 0, 0.0, 0, 0.0, 0.0, [1.0]) + b"\0",  # too long
])
def test_invalid_packets_are_counted_and_dropped(data: bytes) -> None:
    r = PacketReader(COMMAND, 1)
    assert receive(r, data) == Outcome.INVALID
    assert r.invalid == 1 and r.sequence.accepted == 0


def test_a_flipped_bit_fails_the_crc() -> None:
    good = bytearray(hand_packet(COMMAND, 0, 1, 0, 0.0, 0, 0.0, 0.0, [1.0]))
    for byte in (12, 20, 50, len(good) - 1):  # the seq, the time, the payload, the CRC itself
        bad = bytearray(good)
        bad[byte] ^= 0x04
        r = PacketReader(COMMAND, 1)
        assert receive(r, bytes(bad)) == Outcome.INVALID, byte


def test_another_version_is_refused_naming_both() -> None:
    r = PacketReader(MEASUREMENT, 2, peer="the robot")
    with pytest.raises(LinkVersionMismatch, match="version 2, this end speaks version 1") as e:
        receive(r, hand_packet(MEASUREMENT, 0, 2, 0, 0.0, 0, 0.0, 0.0, [0.0] * 6, version=2))
    assert isinstance(e.value, ComanipError) and (e.value.received, e.value.expected) == (2, 1)
    # checked before the size and the CRC: a version-2 packet of another length is refused, not "invalid"
    with pytest.raises(LinkVersionMismatch):
        receive(r, hand_packet(MEASUREMENT, 0, 2, 0, 0.0, 0, 0.0, 0.0, [0.0] * 9, version=2))


def test_another_joint_count_is_refused_naming_both() -> None:
    r = PacketReader(MEASUREMENT, 2)
    with pytest.raises(LinkJointMismatch, match="for 3 joints, this end's robot has 2") as e:
        receive(r, hand_packet(MEASUREMENT, 0, 3, 0, 0.0, 0, 0.0, 0.0, [0.0] * 8))
    assert (e.value.received, e.value.expected) == (3, 2)
    c = PacketReader(COMMAND, 1)
    with pytest.raises(LinkJointMismatch, match="for 2 active joints, this end's robot has 1"):
        receive(c, hand_packet(COMMAND, 0, 2, 0, 0.0, 0, 0.0, 0.0, [0.0] * 2))


def test_sequence_bookkeeping() -> None:
    s = SequenceCounter()
    outcomes = [s.update(x) for x in (5, 6, 9, 9, 7, 10)]
    assert outcomes == [Outcome.ACCEPTED, Outcome.ACCEPTED, Outcome.ACCEPTED, Outcome.DUPLICATE, Outcome.LATE,
                        Outcome.ACCEPTED]
    assert (s.accepted, s.lost, s.duplicate, s.late, s.newest) == (4, 2, 1, 1, 10)  # 7, 8 lost before 9


def test_sequence_wraps_at_2_32() -> None:
    s = SequenceCounter()
    for x in (0xFFFFFFFE, 0xFFFFFFFF, 0, 2):
        assert s.update(x) == Outcome.ACCEPTED
    assert (s.lost, s.newest) == (1, 2)  # 1 lost across the wrap
    assert s.update(0xFFFFFFF0) == Outcome.LATE  # behind, across the wrap
    assert s.update(0x80000003) == Outcome.LATE  # 2^31 + 1 ahead is, in serial arithmetic, 2^31 - 1 behind
    assert s.update(0x80000001) == Outcome.ACCEPTED  # 2^31 - 1 ahead: the farthest ahead a packet can be
