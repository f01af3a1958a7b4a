"""Protocol 2.0 packet layer: CRC against the e-Manual's example packets, stuffing, framing."""

from __future__ import annotations

import pytest
from dynamixel_sdk.protocol2_packet_handler import Protocol2PacketHandler
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.dynamixel.packet import HEADER, crc16, frame, stuff, unstuff
from sim.emulator.protocol2 import (
    CorruptPacket,
    Instruction,
    Packet,
    PacketParser,
    fast_read_status,
    instruction_packet,
    parse_fast_read,
    status_packet,
)

H = "FF FF FD 00"

# (id, instruction, params, full packet) from https://emanual.robotis.com/docs/en/dxl/protocol2/
# ("Instruction Details": the Ping, Read, Write, Reg Write, Action, Factory Reset, Reboot, Clear,
# Sync Read, Sync Write, Bulk Read and Bulk Write examples).
EMANUAL_INSTRUCTIONS = [
    (0x01, Instruction.PING, "", f"{H} 01 03 00 01 19 4E"),
    (0xFE, Instruction.PING, "", f"{H} FE 03 00 01 31 42"),
    (0x01, Instruction.READ, "84 00 04 00", f"{H} 01 07 00 02 84 00 04 00 1D 15"),
    (0x01, Instruction.WRITE, "74 00 00 02 00 00", f"{H} 01 09 00 03 74 00 00 02 00 00 CA 89"),
    (0x01, Instruction.REG_WRITE, "68 00 C8 00 00 00", f"{H} 01 09 00 04 68 00 C8 00 00 00 AE 8E"),
    (0x01, Instruction.ACTION, "", f"{H} 01 03 00 05 02 CE"),
    (0x01, Instruction.FACTORY_RESET, "01", f"{H} 01 04 00 06 01 A1 E6"),
    (0x01, Instruction.REBOOT, "", f"{H} 01 03 00 08 2F 4E"),
    (0x01, Instruction.CLEAR, "01 44 58 4C 22", f"{H} 01 08 00 10 01 44 58 4C 22 B1 DC"),
    (0xFE, Instruction.SYNC_READ, "84 00 04 00 01 02", f"{H} FE 09 00 82 84 00 04 00 01 02 CE FA"),
    (
        0xFE,
        Instruction.SYNC_WRITE,
        "74 00 04 00 01 96 00 00 00 02 AA 00 00 00",
        f"{H} FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87",
    ),
    (
        0xFE,
        Instruction.BULK_READ,
        "01 90 00 02 00 02 92 00 01 00",
        f"{H} FE 0D 00 92 01 90 00 02 00 02 92 00 01 00 1A 05",
    ),
    (
        0xFE,
        Instruction.BULK_WRITE,
        "01 20 00 02 00 A0 00 02 1F 00 01 00 50",
        f"{H} FE 10 00 93 01 20 00 02 00 A0 00 02 1F 00 01 00 50 B7 68",
    ),
]

# (id, error, params, full packet): the status packets of the same examples.
EMANUAL_STATUS = [
    (0x01, 0, "06 04 26", f"{H} 01 07 00 55 00 06 04 26 65 5D"),
    (0x02, 0, "06 04 26", f"{H} 02 07 00 55 00 06 04 26 6F 6D"),
    (0x01, 0, "A6 00 00 00", f"{H} 01 08 00 55 00 A6 00 00 00 8C C0"),
    (0x02, 0, "1F 08 00 00", f"{H} 02 08 00 55 00 1F 08 00 00 BA BE"),
    (0x01, 0, "", f"{H} 01 04 00 55 00 A1 0C"),
    (0x01, 0, "77 00", f"{H} 01 06 00 55 00 77 00 C3 69"),
    (0x02, 0, "24", f"{H} 02 05 00 55 00 24 8B A9"),
]


def hexb(text: str) -> bytes:
    return bytes.fromhex(text)


@pytest.mark.parametrize(("pid", "inst", "params", "wire"), EMANUAL_INSTRUCTIONS)
def test_instruction_packet_matches_emanual_example(pid, inst, params, wire):
    assert instruction_packet(pid, inst, hexb(params)) == hexb(wire)


@pytest.mark.parametrize(("pid", "error", "params", "wire"), EMANUAL_STATUS)
def test_status_packet_matches_emanual_example(pid, error, params, wire):
    assert status_packet(pid, error, hexb(params)) == hexb(wire)


@pytest.mark.parametrize(("pid", "inst", "params", "wire"), EMANUAL_INSTRUCTIONS)
def test_parser_reads_emanual_example(pid, inst, params, wire):
    (pkt,) = PacketParser().feed(hexb(wire))
    assert isinstance(pkt, Packet)
    assert (pkt.id, pkt.instruction, pkt.params, pkt.error) == (pid, inst, hexb(params), None)


def test_crc_of_whole_packet_with_its_crc_appended_is_not_zero_but_checks():
    # The e-Manual CRC has no final XOR, so the check is recomputation, not a zero residue.
    wire = hexb(EMANUAL_INSTRUCTIONS[0][3])
    assert crc16(wire[:-2]) == wire[-2] | wire[-1] << 8


@settings(max_examples=200)
@given(st.binary(max_size=300))
def test_crc16_equals_sdk_update_crc(data):
    assert crc16(data) == Protocol2PacketHandler().updateCRC(0, list(data), len(data))


@given(st.binary(max_size=200))
def test_stuffing_round_trip(body):
    assert unstuff(stuff(body)) == body


@given(st.lists(st.sampled_from([0xFF, 0xFD, 0x00, 0x01]), max_size=60).map(bytes))
def test_stuffed_body_never_contains_a_header(body):
    # Biased alphabet: header fragments are common, so the interesting cases occur.
    stuffed = stuff(body)
    for i in range(len(stuffed) - 3):
        if stuffed[i : i + 3] == b"\xff\xff\xfd":
            assert stuffed[i + 3] == 0xFD
    assert unstuff(stuffed) == body


@given(st.lists(st.sampled_from([0xFF, 0xFD, 0x00, 0x55]), max_size=40).map(bytes))
def test_stuffing_matches_sdk_add_stuffing(params):
    # The SDK stuffs its own instruction packets (txPacket -> addStuffing); ours must agree.
    body = bytes((Instruction.WRITE,)) + params
    length = len(body) + 2
    pkt = [0xFF, 0xFF, 0xFD, 0x00, 0x01, length & 0xFF, length >> 8, *body, 0, 0]
    sdk = Protocol2PacketHandler().addStuffing(pkt)
    sdk_len = sdk[5] | sdk[6] << 8
    assert bytes(sdk[7 : 7 + sdk_len - 2]) == stuff(body)


def test_stuffing_example_from_emanual():
    # "If 0xFF 0xFF 0xFD already exists, add a 0xFD to change it to 0xFF 0xFF 0xFD 0xFD"
    assert stuff(b"\x03\xff\xff\xfd\x01") == b"\x03\xff\xff\xfd\xfd\x01"
    assert unstuff(b"\x03\xff\xff\xfd\xfd\x01") == b"\x03\xff\xff\xfd\x01"


def test_stuffed_packet_length_counts_stuffing_byte_and_parses_back():
    wire = instruction_packet(1, Instruction.WRITE, b"\x14\x00\xff\xff\xfd\xff")
    assert wire[5] == 3 + 7  # INST + 6 params + 1 stuffing byte + CRC(2)
    (pkt,) = PacketParser().feed(wire)
    assert pkt.params == b"\x14\x00\xff\xff\xfd\xff"


packets = st.lists(
    st.tuples(st.integers(0, 252), st.sampled_from(list(Instruction)), st.binary(max_size=20)),
    min_size=1,
    max_size=5,
)
garbage = st.binary(max_size=12).filter(lambda g: b"\xff\xff\xfd" not in g)


@settings(max_examples=150)
@given(packets, st.lists(garbage, min_size=6, max_size=6), st.data())
def test_parser_finds_packets_between_garbage_in_any_split(specs, junk, data):
    wires = [
        status_packet(pid, 0, params)
        if inst == Instruction.STATUS
        else instruction_packet(pid, inst, params)
        for pid, inst, params in specs
    ]
    stream = junk[0] + b"".join(w + junk[i % 5 + 1] for i, w in enumerate(wires))
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=8)))
    parser = PacketParser()
    got: list[Packet | CorruptPacket] = []
    prev = 0
    for cut in [*cuts, len(stream)]:
        got += parser.feed(stream[prev:cut])
        prev = cut
    assert [p.raw for p in got] == wires
    assert all(isinstance(p, Packet) for p in got)


def test_parser_handles_byte_by_byte_feed():
    wire = hexb(EMANUAL_INSTRUCTIONS[2][3])
    parser = PacketParser()
    got = [p for byte in wire for p in parser.feed(bytes((byte,)))]
    assert [p.raw for p in got] == [wire]
    assert parser.pending == 0


def test_parser_keeps_partial_header_at_end_of_chunk():
    wire = hexb(EMANUAL_INSTRUCTIONS[0][3])
    parser = PacketParser()
    assert parser.feed(b"\x00\x13" + wire[:2]) == []
    assert parser.pending == 2
    assert [p.raw for p in parser.feed(wire[2:])] == [wire]
    assert parser.discarded == 2


def test_parser_rejects_bad_crc_and_recovers_on_next_packet():
    good = hexb(EMANUAL_INSTRUCTIONS[0][3])
    bad = good[:-1] + bytes((good[-1] ^ 0x01,))
    parser = PacketParser()
    got = parser.feed(bad + good)
    assert isinstance(got[0], CorruptPacket) and got[0].id == 1
    assert isinstance(got[1], Packet) and got[1].raw == good
    assert parser.crc_errors == 1


def test_parser_finds_packet_inside_corrupt_frame_with_huge_length():
    good = hexb(EMANUAL_INSTRUCTIONS[0][3])
    bogus = HEADER + b"\x01\x20\x00\x02"  # claims 32 bytes, then a real packet starts
    parser = PacketParser()
    got = parser.feed(bogus + good + bytes(40))
    assert [p.raw for p in got if isinstance(p, Packet)] == [good]


def test_parser_reset_drops_partial_packet():
    wire = hexb(EMANUAL_INSTRUCTIONS[2][3])
    parser = PacketParser()
    parser.feed(wire[:6])
    parser.reset()
    assert parser.pending == 0
    assert [p.raw for p in parser.feed(wire)] == [wire]


def test_status_packet_parses_error_and_params():
    wire = status_packet(3, 0x87, b"\x01\x02")
    (pkt,) = PacketParser().feed(wire)
    assert (pkt.id, pkt.is_status, pkt.error, pkt.params) == (3, True, 0x87, b"\x01\x02")


def test_fast_read_status_layout_matches_sdk_expectations():
    entries = [
        (1, 0, b"\x00\x08\x00\x00"),
        (2, 0x80, b"\xff\xff\xfd\x00"),
        (3, 0, b"\x01\x00\x00\x00"),
    ]
    wire = fast_read_status(entries)
    # The SDK's GroupSyncRead.fastSyncReadRxPacket expects (data_length + 4) bytes per servo
    # after the instruction byte, and checks the CRC over the whole packet.
    assert wire[4] == 0xFE
    length = wire[5] | wire[6] << 8
    assert length == 1 + 3 * (4 + 4)
    assert len(wire) == 7 + length
    assert crc16(wire[:-2]) == wire[-2] | wire[-1] << 8
    (pkt,) = PacketParser(unstuff=False).feed(wire)
    assert parse_fast_read(pkt, [4, 4, 4]) == entries


def test_fast_read_status_intermediate_crc_is_running_crc():
    wire = fast_read_status([(1, 0, b"\x10"), (2, 0, b"\x20")])
    first_block_end = 8 + 3  # header .. ERR1 ID1 DATA1
    assert crc16(wire[:first_block_end]) == wire[first_block_end] | wire[first_block_end + 1] << 8


def test_frame_rejects_reserved_ids():
    with pytest.raises(ValueError, match="packet id"):
        frame(0xFD, b"\x01")
    with pytest.raises(ValueError, match="packet id"):
        frame(0xFF, b"\x01")


def test_parse_fast_read_rejects_short_packet():
    wire = fast_read_status([(1, 0, b"\x10\x11")])
    (pkt,) = PacketParser(unstuff=False).feed(wire)
    with pytest.raises(ValueError, match="expected 12 bytes"):
        parse_fast_read(pkt, [2, 2])
