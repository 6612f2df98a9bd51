"""The boom program on the simulated field with guidance over a virtual CAN bus."""

import pytest

from host.boom_session import run_tracking
from plc.boom_params import BoomParams
from plc.soybean_params import ParameterError


def test_tracks_a_parallel_row_and_never_commands_both_ways():
    m, bench, prog = run_tracking("parallel", "paper", 0.5, 12.0, 3)
    assert m["both_commanded"] == 0
    assert m["mean_abs_cm"] < 3.0 and m["within_15cm"] == 1.0
    assert prog.filter.accepted > 300


@pytest.mark.parametrize("controller", ["paper", "improved"])
def test_same_seed_same_run(controller):
    a = run_tracking("s-shape", controller, 0.5, 8.0, 11)
    b = run_tracking("s-shape", controller, 0.5, 8.0, 11)
    assert a[0] == b[0] and a[1].deviation_mm == b[1].deviation_mm


def test_guidance_lost_returns_to_mid_stroke():
    m, bench, prog = run_tracking("parallel", "paper", 0.5, 5.0, 2, camera_off_ms=3000)
    assert prog.filter.lost and prog.loop.state == 3
    assert abs(bench.actuator.pos_mm - 250.0) <= 2.0 + 2.4 + 0.5


def test_boom_parameters_are_validated():
    with pytest.raises(ParameterError, match="l1_mm = 50 is out of range"):
        BoomParams(l1_mm=50)
    with pytest.raises(ParameterError, match="controller 'pid'"):
        BoomParams(controller="pid")
    with pytest.raises(ParameterError, match="hold_ms"):
        BoomParams(hold_ms=5000, lost_ms=1000)


def test_boom_parameters_in_v_memory_are_applied_or_refused():
    from host.runtime import Runtime
    from plc.boom_program import BoomProgram

    prog = BoomProgram()
    rt = Runtime(prog)
    rt.run(scans=2)
    a = BoomParams.address_of("l1_mm")
    assert rt.image.read(f"VW{a}") == 1000
    rt.image.write(f"VW{a}", 1500)
    rt.run(scans=1)
    assert prog.params.l1_mm == 1500 and prog.delay.l1_mm == 1500.0
    rt.image.write(f"VW{a}", 10)               # out of range: refused, block restored
    rt.run(scans=1)
    assert prog.params.l1_mm == 1500 and rt.image.read(f"VW{a}") == 1500
    assert prog.param_errors == 1
