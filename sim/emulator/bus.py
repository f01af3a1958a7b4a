"""The servos on one bus, without a port or a thread: an instruction packet in, status packets out.

Usage::

    from sim.emulator.bus import VirtualBus
    from sim.emulator.protocol2 import Instruction, instruction_packet
    from sim.emulator.virtual_servo import ServoSpec

    bus = VirtualBus([ServoSpec(1), ServoSpec(2)])        # XL430-W250 at 1 Mbps, clock at 0
    (reply,) = bus.handle(instruction_packet(1, Instruction.PING), now=0.0)
    reply.data           # the status packet (model 1060, firmware 48) as the servo sends it
    bus.handle(instruction_packet(1, Instruction.WRITE, bytes((64, 0, 1))), now=0.1)  # torque on
    bus.update(now=1.1)  # motion, the Bus Watchdog and scheduled events up to clock time 1.1

``now`` is the servos' clock [s]: motion, Realtime Tick, the Bus Watchdog, boot silence and the
scheduled hardware errors and power cycles follow it; it never goes back. A :class:`Reply` says
what the line needs to time it (the sender's baud rate and Return Delay Time); when its bytes
reach the host, and what an adapter or an injected fault does to them, is
:mod:`sim.emulator.server`'s, which feeds this bus the packets it reads from the pty. What one
servo does with a read or write is :mod:`sim.emulator.virtual_servo`'s.

Choices where the e-Manual is silent, made here (documented so tests can rely on them):

- Baud mismatch: each servo listens at its Baud Rate(8). When the line's speed (``line_rate``,
  what the host set) differs, the servo ignores the packet, as a real UART would see only
  framing errors (``Stats.ignored_baud``). ``line_rate=None`` (a speed termios cannot name)
  counts as a match. A status packet is sent at the old rate, so a write to Baud Rate(8) is
  still acknowledged (``Reply.rate``, for wire timing, is already the new one).
- The watchdog is fed by any instruction addressed to the servo (its id, broadcast, or its id in
  a sync/bulk list), whether or not it succeeds.
- Fast Sync/Bulk Read: a missing servo leaves a gap, so the master receives a short packet
  (COMM_RX_CORRUPT in the SDK) rather than a shortened but valid one; when the gap is the first
  block, nothing at all. A servo whose firmware predates them ignores the packet entirely (no
  reply, watchdog not fed), as a missing servo. A servo with Status Return Level 0 does not
  answer sync or bulk reads either.
- A unicast packet whose CRC fails is answered with a CRC Error status (``reply_to_bad_crc``),
  whatever the Status Return Level.
- Reboot instruction, :meth:`VirtualBus.boot` and a scheduled power cycle do the same to the
  servo (see :meth:`VirtualServo.boot`); the Reboot's status packet goes out before the boot.
  After any boot but the power-on at start, and after a factory reset, the servo ignores the bus
  for ``boot_silence`` of clock time.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from controller.dynamixel import control_table as ct
from sim.emulator.protocol2 import (
    BROADCAST_ID,
    CorruptPacket,
    ErrorCode,
    Instruction,
    Packet,
    PacketParser,
    fast_read_status,
    status_packet,
)
from sim.emulator.servo_motion import Plant, ProfilePlant
from sim.emulator.virtual_servo import (
    READ_INSTRUCTIONS,
    RefusedError,
    ServoSpec,
    VirtualServo,
    to_raw,
)

__all__ = ["Reply", "Stats", "VirtualBus", "seconds"]

_GROUP_INSTRUCTIONS = frozenset(
    {
        Instruction.SYNC_READ,
        Instruction.FAST_SYNC_READ,
        Instruction.SYNC_WRITE,
        Instruction.BULK_READ,
        Instruction.FAST_BULK_READ,
        Instruction.BULK_WRITE,
    }
)
#: Bytes before the first block of a Fast Sync/Bulk Read status: header(4) + id + len(2) + 0x55.
_FAST_FIRST_BLOCK = 8
#: The Clear instruction's parameters (e-Manual Protocol 2.0, Clear: "Reset Multi-turn").
_CLEAR_MULTI_TURN = b"\x01\x44\x58\x4c\x22"


@dataclass(slots=True)
class Stats:
    """Counters for tests and logs, shared by the bus and its server.

    The bus counts ``packets`` (instruction packets heard), ``corrupt_received`` (frames with a
    bad CRC), ``ignored_baud`` (a servo ignoring a packet at another baud rate) and ``boots``
    (reboots, power cycles and factory resets since the start). The server counts ``replies``
    (put on their way to the host), ``dropped``, ``corrupted``, ``duplicated`` and ``late``
    (replies that reached the host after a later instruction had arrived)."""

    packets: int = 0
    corrupt_received: int = 0
    replies: int = 0
    dropped: int = 0
    corrupted: int = 0
    ignored_baud: int = 0
    late: int = 0
    duplicated: int = 0
    boots: int = 0


@dataclass(frozen=True, slots=True)
class Reply:
    """One status packet the servos put on the line in answer to one packet.

    Attributes
    ----------
    data : bytes
        The bytes as the servos send them (no fault injected). A Fast Sync/Bulk Read is one
        packet for all servos, cut at the first servo that does not answer; empty when that is
        the first (nobody starts the packet: the line stays silent).
    servo : int or None
        Key (id at construction) of the servo that sends it, the first block's for a fast read;
        None only for an empty ``data``.
    rate : int
        The sender's Baud Rate [bit/s] (0 with no sender).
    return_delay : float
        The sender's Return Delay Time [s]: how long it waits after the instruction's last byte.
    blocks : tuple of (int or None, int), or None
        Fast Sync/Bulk Read only: per requested servo in request order, its key (None: it does
        not answer) and the byte offset of its block (ERR ID DATA CRC) in the full packet.
    """

    data: bytes
    servo: int | None
    rate: int = 0
    return_delay: float = 0.0
    blocks: tuple[tuple[int | None, int], ...] | None = None


def seconds(value: float, what: str) -> float:
    """``value`` as a finite duration >= 0 [s], else ValueError naming ``what``."""
    t = float(value)
    if not (math.isfinite(t) and t >= 0.0):
        raise ValueError(f"expected {what} >= 0 [s], got {value}")
    return t


class VirtualBus:
    """Virtual servos sharing one bus; no lock, no thread, no port (the server adds those).

    Parameters
    ----------
    servos : sequence of ServoSpec, optional
        Default: XL430-W250 with ids 1, 2, 3 at tick 2048.
    baudrate : int
        Baud Rate(8) of every servo at start [bit/s]; one of ``control_table.BAUD_RATES``.
    plant : Plant, optional
        Motion source keyed by the servos' initial ids; default :class:`ProfilePlant`.
    start : float
        Clock time [s] of the power-on.
    reply_to_bad_crc : bool
        Answer a unicast packet whose CRC fails with a CRC Error status (else stay silent).
    boot_silence : float
        Clock time [s] a servo ignores the bus after a reboot, power cycle or factory reset
        (not after the power-on at start).
    """

    def __init__(
        self,
        servos: Sequence[ServoSpec] | None = None,
        *,
        baudrate: int = 1_000_000,
        plant: Plant | None = None,
        start: float = 0.0,
        reply_to_bad_crc: bool = True,
        boot_silence: float = 0.0,
    ) -> None:
        specs = list(servos) if servos is not None else [ServoSpec(i) for i in (1, 2, 3)]
        ids = [s.id for s in specs]
        if len(set(ids)) != len(ids) or not all(0 <= i <= 252 for i in ids):
            raise ValueError(f"expected distinct servo ids 0 ~ 252, got {ids}")
        by_rate = {rate: idx for idx, rate in ct.BAUD_RATES.items()}
        if baudrate not in by_rate:
            raise ValueError(f"expected a baud rate in {sorted(by_rate)}, got {baudrate}")
        #: Baud Rate(8) of every servo at start [bit/s].
        self.baudrate = baudrate
        self.plant: Plant = plant or ProfilePlant({s.id: s.position for s in specs}, start=start)
        self.servos: dict[int, VirtualServo] = {
            s.id: VirtualServo(
                s.id,
                ct.model(s.model),
                self.plant,
                by_rate[baudrate],
                start,
                s.voltage,
                firmware=s.firmware,
                status_return_level=s.status_return_level,
            )
            for s in specs
        }
        self.boot_silence = seconds(boot_silence, "boot_silence")
        self.reply_to_bad_crc = reply_to_bad_crc
        self.stats = Stats()
        self._scheduled: list[tuple[float, int, int]] = []  # (clock time, servo key, mask)
        self._scheduled_boots: list[tuple[float, int]] = []  # (clock time, servo key)

    # -- the servos -------------------------------------------------------------------------------

    def servo(self, key: int) -> VirtualServo:
        """The servo created with id ``key``."""
        try:
            return self.servos[key]
        except KeyError:
            raise KeyError(f"expected a servo id in {sorted(self.servos)}, got {key}") from None

    def listening(self, line_rate: int | None, now: float) -> Iterator[VirtualServo]:
        """The servos that hear a packet on a line at ``line_rate`` [bit/s] at clock ``now``:
        Protocol 2.0, not booting, at that baud rate (None: any); counts the others' baud."""
        for servo in self.servos.values():
            if servo.values["Protocol_Type"] != 2 or servo.silent_until > now:
                continue
            if line_rate is not None and ct.BAUD_RATES[servo.values["Baud_Rate"]] != line_rate:
                self.stats.ignored_baud += 1
                continue
            yield servo

    def update(self, now: float) -> None:
        """Integrate motion and fire due watchdogs and scheduled events, in time order, up to
        clock time ``now`` [s]."""
        while True:
            events: list[tuple[float, Callable[[], None]]] = []
            for servo in self.servos.values():
                deadline = servo.watchdog_deadline()
                if deadline is not None and deadline <= now:
                    events.append((deadline, servo.trip_watchdog))
            for item in self._scheduled:
                if item[0] <= now:
                    events.append((item[0], functools.partial(self._fire, item)))
            for boot in self._scheduled_boots:
                if boot[0] <= now:
                    events.append((boot[0], functools.partial(self._fire_boot, boot)))
            if not events:
                break
            t, action = min(events, key=lambda e: e[0])
            self.plant.advance(t)
            action()
        self.plant.advance(now)

    def snapshot(self, now: float) -> dict[str, Any]:
        """``{"t": now, "servos": {"1": {...}, ...}, "stats": {...}}`` after :meth:`update`:
        servos by key with ``id``, ``torque``, ``present``, ``goal``, ``hardware_error``,
        ``bus_watchdog``, ``turn_offset``, ``status_return_level``, ``boots``, ``firmware``."""
        self.update(now)
        servos = {}
        for key, servo in self.servos.items():
            servo.refresh(now)
            v = servo.values
            servos[str(key)] = {
                "id": v["ID"],
                "torque": v["Torque_Enable"],
                "present": v["Present_Position"],
                "goal": v["Goal_Position"],
                "hardware_error": servo.hardware_error,
                "bus_watchdog": v["Bus_Watchdog"],
                "turn_offset": servo.turn_offset,
                "status_return_level": v["Status_Return_Level"],
                "boots": servo.boots,
                "firmware": servo.firmware,
            }
        return {"t": now, "servos": servos, "stats": dataclasses.asdict(self.stats)}

    # -- events on the servos' side ----------------------------------------------------------------

    def boot(self, key: int, now: float) -> None:
        """Reboot (or power-cycle: the same to the servo) servo ``key`` at clock time ``now``."""
        servo = self.servo(key)
        self.update(now)
        self._boot(servo, now)

    def schedule_boot(self, key: int, at: float) -> None:
        """Power-cycle servo ``key`` when the clock reaches ``at`` [s]."""
        self._scheduled_boots.append((at, self.servo(key).key))

    def raise_error(self, key: int, mask: int, now: float) -> None:
        """Latch Hardware Error Status bits ``mask`` of servo ``key`` at clock time ``now``."""
        servo = self.servo(key)
        self.update(now)
        servo.raise_error(mask)

    def schedule_error(self, key: int, mask: int, at: float) -> None:
        """Latch ``mask`` in servo ``key`` when the clock reaches ``at`` [s]."""
        self._scheduled.append((at, self.servo(key).key, mask))

    def clear_schedule(self) -> None:
        """Forget scheduled errors and power cycles (latched errors stay until a boot)."""
        self._scheduled.clear()
        self._scheduled_boots.clear()

    def _fire(self, item: tuple[float, int, int]) -> None:
        self._scheduled.remove(item)
        _, key, mask = item
        self.servos[key].raise_error(mask)

    def _fire_boot(self, item: tuple[float, int]) -> None:
        self._scheduled_boots.remove(item)
        self._boot(self.servos[item[1]], item[0])

    def _boot(self, servo: VirtualServo, at: float) -> None:
        """Boot ``servo`` at clock time ``at`` (motion already integrated up to it)."""
        servo.boot(at)
        servo.silent_until = at + self.boot_silence
        self.stats.boots += 1

    # -- packets ----------------------------------------------------------------------------------

    def handle(
        self, packet_bytes: bytes, now: float, *, line_rate: int | None = None
    ) -> list[Reply]:
        """The servos' answer to one packet (header to CRC) heard at clock time ``now`` [s] on a
        line at ``line_rate`` [bit/s] (None: whatever rate each servo listens at).

        A frame whose CRC fails gets the CRC Error status of the servo it names; a status packet
        none. Raises ValueError unless ``packet_bytes`` is exactly one frame."""
        raw = bytes(packet_bytes)
        items = PacketParser().feed(raw)
        if len(items) != 1 or items[0].raw != raw:
            raise ValueError(
                f"expected the bytes of exactly one packet, got {len(items)} packet(s) in "
                f"{len(raw)} bytes: {raw.hex(' ')}"
            )
        return self.dispatch(items[0], now, line_rate=line_rate)

    def dispatch(
        self,
        item: Packet | CorruptPacket,
        now: float,
        *,
        line_rate: int | None = None,
        listeners: Iterable[VirtualServo] | None = None,
    ) -> list[Reply]:
        """:meth:`handle` for a packet already parsed (the server's parser found it in the
        byte stream). ``listeners``: the servos that hear it, default :meth:`listening`;
        iterated only when needed, so ``Stats.ignored_baud`` counts as :meth:`handle` does."""
        hearing = self.listening(line_rate, now) if listeners is None else listeners
        if isinstance(item, CorruptPacket):
            self.stats.corrupt_received += 1
            if not self.reply_to_bad_crc or item.id == BROADCAST_ID:
                return []
            return [
                self._status(servo, servo.status_error(ErrorCode.CRC), b"")
                for servo in hearing
                if servo.values["ID"] == item.id
            ]
        if item.is_status:
            return []
        self.stats.packets += 1
        self.update(now)
        return self._instruction(item, list(hearing), now)

    def _instruction(self, pkt: Packet, servos: list[VirtualServo], now: float) -> list[Reply]:
        by_id = {s.values["ID"]: s for s in servos}
        inst, p = pkt.instruction, pkt.params
        if pkt.id == BROADCAST_ID:
            targets = servos
        else:
            target = by_id.get(pkt.id)
            targets = [target] if target is not None else []
        if inst in _GROUP_INSTRUCTIONS:
            return self._group(pkt, by_id, now) if pkt.id == BROADCAST_ID else []
        for servo in targets:
            servo.last_rx = now
        replies: list[Reply | None] = []
        if inst == Instruction.PING:
            for servo in sorted(targets, key=lambda s: s.values["ID"]):
                v = servo.values
                params = to_raw(v["Model_Number"], 2) + bytes((v["Firmware_Version"],))
                replies.append(self._reply(servo, servo.status_error(), params, inst))
        else:
            for servo in targets:
                error, params = self._single(servo, inst, p, now)
                if pkt.id != BROADCAST_ID:
                    replies.append(self._reply(servo, servo.status_error(error), params, inst))
                if inst == Instruction.REBOOT and error == 0:
                    self.update(now)
                    self._boot(servo, now)
        return [r for r in replies if r is not None]

    def _single(self, servo: VirtualServo, inst: int, p: bytes, now: float) -> tuple[int, bytes]:
        """Run one unicast-style instruction; returns (error code, reply params)."""
        try:
            if inst == Instruction.READ:
                if len(p) != 4:
                    raise RefusedError(ErrorCode.DATA_LENGTH)
                return 0, servo.read(p[0] | p[1] << 8, p[2] | p[3] << 8, now)
            if inst == Instruction.WRITE:
                if len(p) < 3:
                    raise RefusedError(ErrorCode.DATA_LENGTH)
                servo.write(p[0] | p[1] << 8, p[2:], now)
            elif inst == Instruction.REG_WRITE:
                if len(p) < 3:
                    raise RefusedError(ErrorCode.DATA_LENGTH)
                servo.check_write(p[0] | p[1] << 8, p[2:])
                servo.registered = (p[0] | p[1] << 8, bytes(p[2:]))
            elif inst == Instruction.ACTION:
                if servo.registered is None:
                    raise RefusedError(ErrorCode.INSTRUCTION)  # "Action without Reg Write"
                address, data = servo.registered
                servo.registered = None
                servo.write(address, data, now)
            elif inst == Instruction.REBOOT:
                pass  # booted by the caller after the status packet is made
            elif inst == Instruction.FACTORY_RESET:
                if len(p) != 1 or p[0] not in (0x01, 0x02, 0xFF):
                    raise RefusedError(ErrorCode.DATA_RANGE)
                servo.factory_reset(p[0], now)
                servo.silent_until = now + self.boot_silence
                self.stats.boots += 1
            elif inst == Instruction.CLEAR:
                if bytes(p) != _CLEAR_MULTI_TURN:
                    raise RefusedError(ErrorCode.DATA_RANGE)
                servo.clear_multi_turn()
            else:
                raise RefusedError(ErrorCode.INSTRUCTION)
        except RefusedError as refused:
            return int(refused.code), b""
        return 0, b""

    def _group(self, pkt: Packet, by_id: Mapping[int, VirtualServo], now: float) -> list[Reply]:
        """Sync/bulk read and write (always broadcast)."""
        inst, p = pkt.instruction, pkt.params
        if inst in (Instruction.FAST_SYNC_READ, Instruction.FAST_BULK_READ):
            # Older firmware does not know the instruction: it ignores the packet entirely.
            by_id = {i: s for i, s in by_id.items() if s.has_fast_read}
        requests: list[tuple[int, int, int, bytes]] = []  # (id, address, length, data)
        if inst in (Instruction.SYNC_READ, Instruction.FAST_SYNC_READ, Instruction.SYNC_WRITE):
            if len(p) < 4:
                return []
            address, length = p[0] | p[1] << 8, p[2] | p[3] << 8
            rest = p[4:]
            if inst == Instruction.SYNC_WRITE:
                step = 1 + length
                requests = [
                    (rest[i], address, length, bytes(rest[i + 1 : i + step]))
                    for i in range(0, len(rest) - step + 1, step)
                ]
            else:
                requests = [(sid, address, length, b"") for sid in rest]
        else:
            i = 0
            while i + 5 <= len(p):
                sid, address, length = p[i], p[i + 1] | p[i + 2] << 8, p[i + 3] | p[i + 4] << 8
                data = bytes(p[i + 5 : i + 5 + length]) if inst == Instruction.BULK_WRITE else b""
                requests.append((sid, address, length, data))
                i += 5 + (length if inst == Instruction.BULK_WRITE else 0)
        for sid, *_ in requests:
            if sid in by_id:
                by_id[sid].last_rx = now
        if inst in (Instruction.SYNC_WRITE, Instruction.BULK_WRITE):
            for sid, address, _, data in requests:
                if sid in by_id:
                    self._single(by_id[sid], Instruction.WRITE, to_raw(address, 2) + data, now)
            return []
        results: list[tuple[int, VirtualServo | None, int, bytes]] = []
        for sid, address, length, _ in requests:
            servo = by_id.get(sid)
            if servo is None or servo.values["Status_Return_Level"] < 1:
                results.append((sid, None, 0, b""))
                continue
            error, data = self._single(
                servo, Instruction.READ, to_raw(address, 2) + to_raw(length, 2), now
            )
            results.append((sid, servo, error, data))
        if inst in (Instruction.SYNC_READ, Instruction.BULK_READ):
            replies = [
                self._reply(servo, servo.status_error(error), data, inst)
                for _, servo, error, data in results
                if servo is not None
            ]
            return [r for r in replies if r is not None]
        return self._fast_reply(results, [r[2] for r in requests])

    # -- status packets ---------------------------------------------------------------------------

    @classmethod
    def _reply(cls, servo: VirtualServo, error: int, params: bytes, inst: int) -> Reply | None:
        """The status packet of ``servo`` answering ``inst``, unless its Status Return Level
        says not to (a ping is always answered)."""
        level = servo.values["Status_Return_Level"]
        if inst != Instruction.PING and (
            level == 0 or (level == 1 and inst not in READ_INSTRUCTIONS)
        ):
            return None
        return cls._status(servo, error, params)

    @staticmethod
    def _status(servo: VirtualServo, error: int, params: bytes) -> Reply:
        return Reply(status_packet(servo.values["ID"], error, params), servo.key, *_timing(servo))

    @staticmethod
    def _fast_reply(
        results: Sequence[tuple[int, VirtualServo | None, int, bytes]], lengths: Sequence[int]
    ) -> list[Reply]:
        """The one packet of a Fast Sync/Bulk Read (none for an empty id list)."""
        if not results:
            return []
        entries: list[tuple[int, int, bytes]] = []
        blocks: list[tuple[int | None, int]] = []
        offset = _FAST_FIRST_BLOCK
        for (sid, servo, error, data), length in zip(results, lengths, strict=True):
            # A refused read still fills its slot, padded to the requested length.
            block = bytes(data).ljust(length, b"\0")[:length]
            entries.append((sid, 0 if servo is None else servo.status_error(error), block))
            blocks.append((None if servo is None else servo.key, offset))
            offset += length + 4
        data = fast_read_status(entries)
        gap = next((o for key, o in blocks if key is None), None)
        first = results[0][1]
        if first is None:
            return [Reply(b"", None, blocks=tuple(blocks))]  # nobody starts the packet
        if gap is not None:
            data = data[:gap]  # the master waits for the rest and reports a short packet
        return [Reply(data, first.key, *_timing(first), blocks=tuple(blocks))]


def _timing(servo: VirtualServo) -> tuple[int, float]:
    """(Baud Rate [bit/s], Return Delay Time [s]) of ``servo`` now."""
    v = servo.values
    return ct.BAUD_RATES[v["Baud_Rate"]], v["Return_Delay_Time"] * ct.RETURN_DELAY_UNIT_S
