"""The boom program beside its FBs: independence from the wheel encoder's origin and the
outputs of QB0 it does not own. (Added after the mutation run of docs/testing.md; the next
`make mutation` counts them once this file is in its test selection.)"""

from hypothesis import given, settings
from hypothesis import strategies as st

from plc.boom_params import BoomParams
from plc.boom_program import BoomProgram, put_guidance
from plc.image import ProcessImage
from sim.strategies import encoder_origins


def _boom_run(controller, origin, scans=600, speed_counts=7):
    prog = BoomProgram(BoomParams(controller=controller))
    img = ProcessImage()
    out = []
    pos = 250.0 * 4
    for k in range(scans):
        img.HC[2] = ((origin + k * speed_counts + 2**31) % 2**32) - 2**31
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
@settings(max_examples=20, deadline=None)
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
