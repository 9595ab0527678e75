"""The robot link's packet format, version 1: what the controller and a robot driver exchange over UDP.

One datagram is one packet, little-endian, ``52 + 8m`` bytes::

    offset size field
    0      4    magic, the bytes b"CMNP"
    4      2    version, u16 = 1
    6      1    kind, u8: 1 MEASUREMENT (robot -> controller), 2 COMMAND (controller -> robot)
    7      1    flags, u8. MEASUREMENT: bit0 FORCE_FRESH (a new force sample), bit1 WATCHDOG (the robot applies
                zero torque: no command for N periods), bit2 CLIPPED (the robot clipped the torque to its
                limits), bit3 HOLDING (brakes on: no controller yet, or the controller said HOLD).
                COMMAND: bit0 HOLD (brakes on: the controller has not started or has finished; tau is ignored).
    8      2    joints, u16: MEASUREMENT: n (all joints, model order, passive included); COMMAND: n_active
    10     2    reserved, u16 = 0
    12     4    seq, u32: the sender's packet counter (+1 per packet, wraps at 2^32)
    16     8    time, f64: the sender's monotonic clock [s] at sending
    24     4    echo_seq, u32: seq of the newest packet received from the peer (0xFFFFFFFF: none yet)
    28     4    reserved, u32 = 0
    32     8    echo_time, f64: that packet's ``time`` (the peer's clock)
    40     8    hold, f64: [s] from receiving that packet to sending this one
    48     8m   payload, f64: MEASUREMENT q[n], v[n], force[2] (m = 2n + 2; joint angles [rad] and velocities
                [rad/s] in the URDF model's joint order, the force sensor's reading [N] in the motion plane's basis
                e1, e2); COMMAND tau[n_active] [N m] (m = n_active, the active joints in model order)
    48+8m  4    crc, u32: CRC-32 (IEEE 802.3, as zlib.crc32) of bytes [0, 48 + 8m)

A receiver checks, in this order:

1. size >= 52 and the magic, else the packet is foreign: counted invalid, dropped;
2. the version: another one is an error naming both versions (:class:`LinkVersionMismatch`); the peer is refused;
3. the kind: not the kind this end receives: counted invalid, dropped;
4. joints: another count is an error naming both counts (:class:`LinkJointMismatch`); the peer is refused;
5. size == 52 + 8m and the CRC, else truncated or corrupted: counted invalid, dropped.

Then the sequence number, by serial arithmetic: ``d`` is the signed 32-bit difference of ``seq`` to the newest
accepted one. ``d > 0``: accepted (``d - 1`` packets counted lost); ``d == 0``: a duplicate (counted, dropped);
``d < 0``: late or reordered (counted late, dropped). The first valid packet is accepted.

Timing: both ends pace themselves on their own monotonic clock at the control period. Each period the controller
takes the newest measurement and sends one COMMAND; the robot applies the newest command (zero-order hold), steps,
and sends one MEASUREMENT to the address the newest valid command came from. The robot stays HOLDING (brakes on,
state frozen) until the first command without HOLD. The controller's round-trip time, from a measurement that
echoes one of its commands, is ``now - echo_time - hold`` (its own clock; it includes the time the measurement
waited to be read).

Python: :class:`PacketWriter` fills and sends a preallocated buffer; :class:`PacketReader` checks a received
buffer in place (nothing allocated per packet beyond Python's numbers).
"""

from __future__ import annotations

import enum
import struct
import zlib
from dataclasses import asdict, dataclass
from typing import Any, TypeVar

import numpy as np

from comanip.exceptions import ComanipError

__all__ = [
    "COMMAND",
    "HEADER",
    "HEADER_SIZE",
    "MAGIC",
    "MEASUREMENT",
    "NO_ECHO",
    "VERSION",
    "CommandFlag",
    "LinkError",
    "LinkJointMismatch",
    "LinkVersionMismatch",
    "MeasurementFlag",
    "Outcome",
    "PacketCounts",
    "PacketReader",
    "PacketWriter",
    "SequenceCounter",
    "packet_size",
    "payload_length",
]

MAGIC = b"CMNP"
VERSION = 1
MEASUREMENT, COMMAND = 1, 2
NO_ECHO = 0xFFFFFFFF  # echo_seq before anything was received from the peer
#: magic, version, kind, flags, joints, reserved, seq, time, echo_seq, reserved, echo_time, hold
HEADER = struct.Struct("<4sHBBHHIdIIdd")
HEADER_SIZE = HEADER.size  # 48
_CRC = struct.Struct("<I")
_PREFIX = struct.Struct("<4sHBBH")  # what is read before the size check: magic, version, kind, flags, joints
_KIND_NAMES = {MEASUREMENT: "MEASUREMENT", COMMAND: "COMMAND"}


class MeasurementFlag(enum.IntFlag):
    """The flags of a MEASUREMENT."""

    FORCE_FRESH = 1
    WATCHDOG = 2
    CLIPPED = 4
    HOLDING = 8


class CommandFlag(enum.IntFlag):
    """The flags of a COMMAND."""

    HOLD = 1


class Outcome(enum.IntEnum):
    """What a receiver made of one packet."""

    ACCEPTED = 0
    DUPLICATE = 1
    LATE = 2
    INVALID = 3


class LinkError(ComanipError):
    """The robot link failed (a peer refused, not answering, an address that is not a robot's)."""


class LinkVersionMismatch(LinkError):
    """The peer speaks another version of the packet format; ``received`` and ``expected`` are the versions."""

    def __init__(self, received: int, expected: int = VERSION, peer: str = "the peer") -> None:
        self.received, self.expected, self.peer = int(received), int(expected), peer
        super().__init__(f"{peer} sends packets of version {self.received}, this end speaks version "
                         f"{self.expected}: refused. Run both ends with the same packet format (update the robot "
                         "driver or comanip).")


class LinkJointMismatch(LinkError):
    """The peer's joint count is not this end's; ``received`` and ``expected`` are the counts of ``kind``'s
    ``joints`` field (a MEASUREMENT counts every joint, a COMMAND the active ones)."""

    def __init__(self, received: int, expected: int, kind: int, peer: str = "the peer") -> None:
        self.received, self.expected, self.kind, self.peer = int(received), int(expected), int(kind), peer
        what = "joints" if kind == MEASUREMENT else "active joints"
        super().__init__(f"{peer} sends {_KIND_NAMES.get(kind, kind)} packets for {self.received} {what}, this "
                         f"end's robot has {self.expected}: refused. Give both ends the same robot (URDF and "
                         "locked joints).")


def payload_length(kind: int, joints: int) -> int:
    """The payload's number of float64 ``m``: ``2·joints + 2`` for a MEASUREMENT, ``joints`` for a COMMAND."""
    return 2 * joints + 2 if kind == MEASUREMENT else joints


def packet_size(kind: int, joints: int) -> int:
    """The packet's size in bytes, ``52 + 8m``."""
    return HEADER_SIZE + 8 * payload_length(kind, joints) + _CRC.size


class SequenceCounter:
    """The receiver's bookkeeping of the sender's ``seq`` (serial arithmetic on 32 bits).

    Attributes:
        newest: the newest accepted ``seq`` (None before the first); accepted, lost, duplicate, late: counts.
    """

    __slots__ = ("accepted", "duplicate", "late", "lost", "newest")

    def __init__(self) -> None:
        self.newest: int | None = None
        self.accepted = self.lost = self.duplicate = self.late = 0

    def update(self, seq: int) -> Outcome:
        """Count ``seq``: ACCEPTED (``d - 1`` lost before it), DUPLICATE or LATE."""
        if self.newest is None:
            d = 1
        else:
            d = ((seq - self.newest + 0x80000000) & 0xFFFFFFFF) - 0x80000000
        if d > 0:
            self.lost += d - 1
            self.accepted += 1
            self.newest = seq
            return Outcome.ACCEPTED
        if d == 0:
            self.duplicate += 1
            return Outcome.DUPLICATE
        self.late += 1
        return Outcome.LATE


class PacketWriter:
    """The packets one end sends: a buffer allocated once, ``payload`` filled in place, then :meth:`encode`.

    Args:
        kind: MEASUREMENT or COMMAND; joints: the ``joints`` field (n, or n_active for a COMMAND).

    Attributes:
        payload: the payload's float64 values (m,), a view of the buffer; seq: the next packet's ``seq``.
    """

    def __init__(self, kind: int, joints: int) -> None:
        self.kind, self.joints = int(kind), int(joints)
        self.m = payload_length(kind, joints)
        self.size = packet_size(kind, joints)
        self.buffer = bytearray(self.size)
        self.view = memoryview(self.buffer)
        self.payload = np.frombuffer(self.buffer, dtype="<f8", count=self.m, offset=HEADER_SIZE)
        self._crc_at = HEADER_SIZE + 8 * self.m
        self.seq = 0

    def encode(self, flags: int, time: float, echo_seq: int = NO_ECHO, echo_time: float = 0.0,
               hold: float = 0.0) -> memoryview:
        """The next packet (the header, ``payload`` as it is, the CRC) as a view of the buffer; ``seq`` advances."""
        HEADER.pack_into(self.buffer, 0, MAGIC, VERSION, self.kind, int(flags), self.joints, 0, self.seq, time,
                         echo_seq, 0, echo_time, hold)
        _CRC.pack_into(self.buffer, self._crc_at, zlib.crc32(self.view[: self._crc_at]))
        self.seq = (self.seq + 1) & 0xFFFFFFFF
        return self.view


class PacketReader:
    """The packets one end receives: checked in place in one buffer (the order of the module's documentation).

    Args:
        kind: the kind this end receives; joints: the ``joints`` field it expects; peer: how errors name the peer.

    After :meth:`check` returned ACCEPTED, the packet's fields are attributes: ``flags``, ``seq``, ``time``,
    ``echo_seq``, ``echo_time``, ``hold`` and ``payload`` (a view of the buffer: read it before the next packet is
    received into it). ``invalid`` counts foreign, truncated and corrupted packets and those of the other kind;
    ``sequence`` the rest (:class:`SequenceCounter`).
    """

    def __init__(self, kind: int, joints: int, peer: str = "the peer") -> None:
        self.kind, self.joints, self.peer = int(kind), int(joints), peer
        self.m = payload_length(kind, joints)
        self.size = packet_size(kind, joints)
        self.buffer = bytearray(max(65536, self.size + 1))  # a UDP datagram's largest payload: nothing is cut
        self.view = memoryview(self.buffer)
        self.payload = np.frombuffer(self.buffer, dtype="<f8", count=self.m, offset=HEADER_SIZE)
        self._crc_at = HEADER_SIZE + 8 * self.m
        self.sequence = SequenceCounter()
        self.invalid = 0
        self.flags = self.seq = self.echo_seq = 0
        self.time = self.echo_time = self.hold = 0.0

    def check(self, nbytes: int) -> Outcome:
        """Check the ``nbytes`` received into :attr:`buffer`.

        Raises:
            LinkVersionMismatch, LinkJointMismatch: the peer must be refused.
        """
        buf = self.buffer
        if nbytes < HEADER_SIZE + _CRC.size or buf[:4] != MAGIC:
            self.invalid += 1
            return Outcome.INVALID
        _, version, kind, _, joints = _PREFIX.unpack_from(buf)
        if version != VERSION:
            raise LinkVersionMismatch(version, VERSION, self.peer)
        if kind != self.kind:
            self.invalid += 1
            return Outcome.INVALID
        if joints != self.joints:
            raise LinkJointMismatch(joints, self.joints, kind, self.peer)
        if nbytes != self.size or _CRC.unpack_from(buf, self._crc_at)[0] != zlib.crc32(self.view[: self._crc_at]):
            self.invalid += 1
            return Outcome.INVALID
        _, _, _, flags, _, _, seq, time, echo_seq, _, echo_time, hold = HEADER.unpack_from(buf)
        outcome = self.sequence.update(seq)
        if outcome == Outcome.ACCEPTED:
            self.flags, self.seq, self.time = flags, seq, time
            self.echo_seq, self.echo_time, self.hold = echo_seq, echo_time, hold
        return outcome


_Counts = TypeVar("_Counts", bound="PacketCounts")


@dataclass(frozen=True)
class PacketCounts:
    """The packet counts both ends of the link report: what this end sent, and what it made of what it received.

    Attributes:
        sent: packets sent; received: packets accepted; lost, duplicate, late, invalid: packets missing in the
            sequence, duplicated, late or reordered, foreign or corrupted (the module's checks).
    """

    sent: int
    received: int
    lost: int
    duplicate: int
    late: int
    invalid: int

    @classmethod
    def of(cls: type[_Counts], reader: PacketReader, sent: int, **figures: Any) -> _Counts:
        """The counts of ``reader`` and ``sent``, with a subclass's other ``figures``."""
        s = reader.sequence
        return cls(sent=sent, received=s.accepted, lost=s.lost, duplicate=s.duplicate, late=s.late,
                   invalid=reader.invalid, **figures)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)
