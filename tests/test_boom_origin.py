"""The boom program beside its FBs: independence from the wheel encoder's origin and the
outputs of QB0 it does not own. (Added after the mutation run of docs/testing.md; the next
`make mutation` counts them once this file is in its test selection.)"""

from hypothesis import given, settings
from hypothesis import strategies as st

from plc.boom_params import BoomParams
from plc.boom_program import BoomProgram, put_guidance
from plc.image import ProcessImage
from sim.conveyor import wrap_dint
from sim.strategies import encoder_origins
from tests.budget import examples


def _boom_run(controller, origin, scans=600, speed_counts=7):
    prog = BoomProgram(BoomParams(controller=controller))
    img = ProcessImage()
    out = []
    pos = 250.0 * 4
    for k in range(scans):
        img.HC[2] = wrap_dint(origin + k * speed_counts)
        img.HC[1] = int(pos)
        if k % 3 == 0:
            put_guidance(img, 0.5, 8.0 if (k // 150) % 2 else -6.0, k // 3, True)
        else:
            img.V[1207] &= 0xFD
        img.update_system_bits(k == 0, 10 * k)
        prog.scan(img, 10 * k)
        q = img.Q[0]
        pos += 9.6 * (bool(q & 0x08) - bool(q & 0x04))      # 240 mm/s at 4 counts/mm
        out.append((q, img.get_word("V", 1402), img.get_word("V", 1406),
                    img.get_word("V", 1408)))
    return out


@given(st.sampled_from(["paper", "improved"]), encoder_origins(travel_counts=4000))
@settings(max_examples=examples(20), deadline=None)
def test_the_boom_does_not_depend_on_the_wheel_encoders_origin(controller, origin):
    """HC2 counts the vehicle's travel from wherever it stands at the first scan, across the
    DINT wrap too: the same drive gives the same outputs scan by scan."""
    ref = _boom_run(controller, 0)
    assert _boom_run(controller, origin) == ref
    assert {o[1] for o in ref} > {2500} and {o[3] for o in ref} == {0, 700}   # it steered


def test_the_boom_program_leaves_the_other_outputs_alone():
    prog = BoomProgram()
    img = ProcessImage()
    img.Q[0] = 0xF2                               # Q0.1, Q0.4-Q0.7 belong to someone else
    img.HC[1] = 100 * 4                           # at 100 mm: init drives right to mid
    img.update_system_bits(True, 0)
    prog.scan(img, 0)
    assert img.Q[0] == 0xF2 | 0x01 | 0x08          # PWM and shift right added
    img.HC[1] = 400 * 4
    prog.scan(img, 10)
    assert img.Q[0] == 0xF2 | 0x01 | 0x04          # shift left, right cleared
    img.HC[1] = 250 * 4
    prog.scan(img, 20)
    assert img.Q[0] == 0xF2                        # at mid: all ours off


def test_put_guidance_writes_the_documented_block_and_nothing_else():
    img = ProcessImage()
    img.V[1190:1220] = bytes([0xAA]) * 30
    put_guidance(img, -1.23, 4.56, 300, True, new=True, aim_distance_cm=123.4, quality_pct=87)
    assert img.read("VW1200", signed=True) == -123 and img.read("VW1202", signed=True) == 456
    assert img.read("VW1204") == 1234 and img.read("VB1206") == 300 & 0xFF
    assert img.read("VB1207") == 3 and img.read("VW1208") == 87
    assert bytes(img.V[1190:1200]) == bytes([0xAA]) * 10
    assert bytes(img.V[1210:1220]) == bytes([0xAA]) * 10
    put_guidance(img, 0.0, 0.0, 1, False, new=False)
    assert img.read("VB1207") == 0 and img.read("VW1204") == 0 and img.read("VW1208") == 0
    put_guidance(img, 0.0, 0.0, 2, False)
    assert img.read("VB1207") == 2                # new, no line


def test_the_program_reads_the_heading_in_hundredths_of_a_degree():
    prog = BoomProgram()
    img = ProcessImage()
    for k, heading in enumerate((5.0, 5.01, -5.01)):
        put_guidance(img, heading, 1.0, k, True)
        img.update_system_bits(k == 0, 10 * k)
        prog.scan(img, 10 * k)
    assert (prog.filter.accepted, prog.filter.replaced) == (1, 2)


def test_only_i0_4_and_i0_5_are_the_end_switches():
    prog = BoomProgram()
    img = ProcessImage()
    img.I[0] = 0xCF                               # every input but I0.4 / I0.5
    img.update_system_bits(True, 0)
    prog.scan(img, 0)
    assert img.get_word("V", 1406) & 1 == 0
    img.I[0] = 0x10
    prog.scan(img, 10)
    assert img.get_word("V", 1406) & 1 == 1


def test_travel_is_in_mm_by_the_wheel_encoders_counts_per_m():
    prog = BoomProgram(BoomParams(controller="improved", wheel_counts_per_m=2000))
    img = ProcessImage()
    for k in range(20):
        img.HC[2] = 1000 + 20 * k                 # 20 counts a scan = 10 mm = 1 m/s
        img.update_system_bits(k == 0, 10 * k)
        prog.scan(img, 10 * k)
    assert img.get_word("V", 1408) == 1000        # mm/s
    put_guidance(img, 0.0, 5.0, 1, True)
    img.HC[2] += 20
    prog.scan(img, 200)
    # a frame taken at 200 mm of travel is due l1 - v * lag later: 2000 - 358 mm on
    assert prog.window.q_due[prog.window.head] == 200.0 + 2000.0 - 1000.0 * 0.358


def test_every_refused_boom_block_is_counted():
    prog = BoomProgram()
    img = ProcessImage()
    img.update_system_bits(True, 0)
    prog.scan(img, 0)
    img.update_system_bits(False, 10)
    for k, bad in enumerate((50, 9000)):
        img.set_word("V", BoomParams.address_of("l1_mm"), bad)
        prog.scan(img, 10 + 10 * k)
        assert img.get_word("V", BoomParams.address_of("l1_mm")) == 2000
    assert prog.param_errors == 2
