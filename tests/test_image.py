"""The S7-200 SMART process image: addressing, byte order, signed views and every error."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from plc.image import (ANALOG_WORDS, BYTE_AREA_SIZES, AddressError, ProcessImage,
                       parse_address)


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
    with pytest.raises(AddressError, match=words):
        img.write(addr, value)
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
