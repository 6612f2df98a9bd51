"""The S7-200 SMART process image: addressing, byte order, signed views and every error."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

import plc.image
from plc.image import (ANALOG_WORDS, BYTE_AREA_SIZES, Address, AddressError, ProcessImage,
                       parse_address)


@pytest.fixture(autouse=True)
def fresh_parser():
    """Every test parses its addresses itself: the parser's cache must not answer for it."""
    plc.image._CACHE.clear()
    yield
    plc.image._CACHE.clear()


def test_words_are_big_endian_like_the_s7():
    img = ProcessImage()
    img.write("VW100", 0x1234)
    assert img.read("VB100") == 0x12 and img.read("VB101") == 0x34
    img.write("VD204", 0x01020304)
    assert [img.read(f"VB{i}") for i in range(204, 208)] == [1, 2, 3, 4]
    assert img.read("VW204") == 0x0102 and img.read("VW206") == 0x0304


def test_bits_map_onto_bytes():
    img = ProcessImage()
    img.write("Q0.0", True)
    img.write("Q0.7", 1)
    assert img.read("QB0") == 0x81
    img.write("I1.3", True)
    assert img.read("IW0") == 0x0008
    assert img.read("I1.3") is True and img.read("I1.2") is False
    img.write("M31.7", True)
    assert img.read("MB31") == 0x80


def test_signed_and_unsigned_views():
    img = ProcessImage()
    img.write("VW0", -2)
    assert img.read("VW0") == 0xFFFE
    assert img.read("VW0", signed=True) == -2
    img.write("VD4", -100000)
    assert img.read("VD4", signed=True) == -100000
    assert img.read("VD4") == (1 << 32) - 100000
    img.write("AIW16", 0xFFFF)
    assert img.read("AIW16") == -1 and img.read_unsigned("AIW16") == 0xFFFF
    img.write("HC0", -5)
    assert img.read("HC0") == -5 and img.read_unsigned("HC0") == (1 << 32) - 5


def test_aiw_index_is_byte_address_over_two():
    img = ProcessImage()
    img.write("AIW16", 27648)
    img.write("AIW18", 5530)
    assert img.AIW[8] == 27648 and img.AIW[9] == 5530
    assert img.read("AIW110") == 0


def test_addresses_are_case_and_space_tolerant():
    assert parse_address(" vw100 ") == parse_address("VW100")


@given(st.sampled_from(["I", "Q", "M", "V", "SM"]), st.sampled_from(["B", "W", "D"]),
       st.data())
def test_round_trip_every_width(area, width, data):
    n = {"B": 1, "W": 2, "D": 4}[width]
    byte = data.draw(st.integers(0, BYTE_AREA_SIZES[area] - n))
    bits = 8 * n
    value = data.draw(st.integers(-(1 << (bits - 1)), (1 << bits) - 1))
    img = ProcessImage()
    addr = f"{area}{width}{byte}"
    img.write(addr, value)
    assert img.read(addr) == value & ((1 << bits) - 1)
    signed = img.read(addr, signed=True)
    assert signed & ((1 << bits) - 1) == value & ((1 << bits) - 1)
    assert -(1 << (bits - 1)) <= signed < (1 << (bits - 1))


@given(st.sampled_from(["I", "Q", "M", "V", "SM"]), st.data())
def test_bit_round_trip_leaves_neighbours_alone(area, data):
    byte = data.draw(st.integers(0, BYTE_AREA_SIZES[area] - 1))
    bit = data.draw(st.integers(0, 7))
    before = data.draw(st.integers(0, 255))
    img = ProcessImage()
    img.write(f"{area}B{byte}", before)
    img.write(f"{area}{byte}.{bit}", True)
    assert img.read(f"{area}B{byte}") == before | (1 << bit)
    img.write(f"{area}{byte}.{bit}", False)
    assert img.read(f"{area}B{byte}") == before & ~(1 << bit) & 0xFF


@given(st.sampled_from(["AIW", "AQW"]), st.integers(0, ANALOG_WORDS - 1),
       st.integers(-32768, 32767))
def test_analog_round_trip(area, word, value):
    img = ProcessImage()
    img.write(f"{area}{2 * word}", value)
    assert img.read(f"{area}{2 * word}") == value


@pytest.mark.parametrize("bad, words", [
    ("VW", "malformed"),
    ("X0.0", "malformed"),
    ("I0.8", "bit number 8"),
    ("I32.0", "out of range"),
    ("QB32", "out of range"),
    ("VD16381", "out of range"),
    ("VB16384", "out of range"),
    ("AIW17", "even"),
    ("AIW112", "AIW110"),
    ("AQW200", "AQW110"),
    ("HC6", "HC0..HC5"),
    ("VW100.1", "malformed"),
    ("", "malformed"),
    ("AIB16", "malformed"),
])
def test_bad_addresses_name_themselves(bad, words):
    with pytest.raises(AddressError) as e:
        parse_address(bad)
    assert words in str(e.value)
    assert repr(bad) in str(e.value)
    img = ProcessImage()
    with pytest.raises(AddressError):
        img.read(bad)
    with pytest.raises(AddressError):
        img.write(bad, 0)


def test_non_string_address_is_refused():
    with pytest.raises(AddressError, match="string"):
        parse_address(100)


@pytest.mark.parametrize("addr, value, words", [
    ("VW0", 70000, "16 bits"),
    ("VB0", -129, "8 bits"),
    ("VD0", 1 << 32, "32 bits"),
    ("AIW16", 70000, "16 bits"),
    ("HC0", 1 << 33, "32 bits"),
    ("VW0", 1.5, "integer"),
    ("VW0", True, "integer"),
    ("Q0.0", 2, "True/False"),
    ("Q0.0", "on", "True/False"),
])
def test_bad_values_are_refused_and_not_written(addr, value, words):
    img = ProcessImage()
    with pytest.raises(AddressError, match=words) as e:
        img.write(addr, value)
    assert addr in str(e.value)             # the message names the address
    assert img.read(addr) in (0, False)


def test_bit_has_no_unsigned_word_view():
    with pytest.raises(AddressError, match="bit"):
        ProcessImage().read_unsigned("I0.0")


def test_system_bits():
    img = ProcessImage()
    img.update_system_bits(True, 0)
    assert img.read("SM0.0") and img.read("SM0.1")
    img.update_system_bits(False, 10)
    assert img.read("SM0.0") and not img.read("SM0.1")
    img.update_system_bits(False, 500)
    assert img.read("SM0.5")
    img.update_system_bits(False, 999)
    assert img.read("SM0.5")
    img.update_system_bits(False, 1000)
    assert not img.read("SM0.5")
    img.update_system_bits(False, 30000)
    assert img.read("SM0.4")


@pytest.mark.parametrize("text, parsed", [
    ("I0.7", Address("I0.7", "I", "X", 0, 7)),
    ("sm0.1", Address("SM0.1", "SM", "X", 0, 1)),
    ("V10.3", Address("V10.3", "V", "X", 10, 3)),
    ("QB3", Address("QB3", "Q", "B", 3)),
    ("MW4", Address("MW4", "M", "W", 4)),
    ("VD204", Address("VD204", "V", "D", 204)),
    (" aiw16 ", Address("AIW16", "AIW", "W", 16)),
    ("AQW110", Address("AQW110", "AQW", "W", 110)),
    ("HC5", Address("HC5", "HC", "D", 5)),
])
def test_parse_gives_area_width_byte_and_bit(text, parsed):
    assert parse_address(text) == parsed
    assert parse_address(text) == parsed    # and the cached answer is the same
    assert parsed.bits == {"X": 1, "B": 8, "W": 16, "D": 32}[parsed.width]


def test_bit_7_is_the_last_bit_of_a_byte():
    img = ProcessImage()
    img.write("Q0.7", True)
    assert img.Q[0] == 0x80 and img.get_bit("Q", 0, 7) and not img.get_bit("Q", 0, 6)
    with pytest.raises(AddressError, match="bit number 8 is not in 0..7"):
        parse_address("Q0.8")


@given(st.integers(0, 7), st.integers(0, 31))
def test_get_and_set_bit_by_number(bit, byte):
    img = ProcessImage()
    img.set_bit("M", byte, bit, True)
    assert img.M[byte] == 1 << bit
    assert [img.get_bit("M", byte, b) for b in range(8)] == [b == bit for b in range(8)]
    img.set_bit("M", byte, bit, False)
    assert img.M[byte] == 0


@given(st.integers(0, BYTE_AREA_SIZES["V"] - 4), st.integers(-2**31, 2**32 - 1))
def test_dword_helpers_are_big_endian_and_wrap(byte, value):
    img = ProcessImage()
    img.set_dword("V", byte, value)
    u = value & 0xFFFFFFFF
    assert bytes(img.V[byte:byte + 4]) == u.to_bytes(4, "big")
    assert img.get_dword("V", byte) == u == img.read(f"VD{byte}")
    assert img.get_dword("V", byte, signed=True) == (u - 2**32 if u >> 31 else u)
    assert img.V[byte + 4:byte + 5] in (bytearray(b"\0"), bytearray())


@given(st.integers(0, 5), st.integers(-2**31, 2**32 - 1))
def test_hc_holds_signed_dint(n, value):
    img = ProcessImage()
    img.write(f"HC{n}", value)
    u = value & 0xFFFFFFFF
    assert img.HC[n] == (u - 2**32 if u >= 2**31 else u)
    assert img.read_unsigned(f"HC{n}") == u
