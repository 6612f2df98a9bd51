"""The boom program's parameter block (V memory from VW1300), one table for the program, the
docs and the Modbus map, with the paper's values where it gives them (Zheng et al. 2023)."""

from __future__ import annotations

from plc.params import Param, ParamBlock, ParamStruct

__all__ = ["BOOM_PARAMS", "BOOM_PARAM_BASE", "BOOM_STATUS_BASE", "BOOM_STATUS_WORDS",
           "BoomParams", "CONTROLLERS", "BoomParamBlock"]

CONTROLLERS = ("paper", "improved")
BOOM_PARAM_BASE = 1300
BOOM_STATUS_BASE = 1400

BOOM_PARAMS: tuple[Param, ...] = (
    Param("controller", "code", 0, 0, 1, "0 paper (sec. 2.3.2-2.3.3), 1 improved (ours)"),
    Param("stroke_mm", "mm", 500, 100, 2000, "linear actuator stroke 500 mm (sec. 2.3.2)"),
    Param("actuator_mm_s", "mm/s", 240, 10, 2000, "actuator speed 240 mm/s (sec. 2.3.2)"),
    Param("l1_mm", "mm", 2000, 100, 5000,
          "l1: aiming point to nozzle, formula (7) (ours: the paper gives none; 2 m puts the "
          "speed boundary l1 / t_theory at 0.95 m/s, above its fastest run, 0.71 m/s)"),
    Param("t1_ms", "ms", 32, 0, 1000, "identification and localisation time t1 = 32 ms"),
    Param("t2_ms", "ms", 1, 0, 1000, "CAN communication time t2 = 1 ms"),
    Param("tolerance_x10_mm", "mm x10", 20, 1, 500, "ours: target reached within this"),
    Param("soft_margin_mm", "mm", 2, 0, 100, "ours: soft stroke limit from either end"),
    Param("max_heading_x10_deg", "deg x10", 50, 1, 900,
          "frames beyond 5 deg are distorted (sec. 2.4.3)"),
    Param("max_offset_cm", "cm", 20, 1, 100, "frames beyond 20 cm are distorted (sec. 2.4.3)"),
    Param("hold_ms", "ms", 300, 10, 10000, "ours: no valid frame this long: hold the boom"),
    Param("lost_ms", "ms", 2000, 10, 30000, "ours: no valid frame this long: back to mid-stroke"),
    Param("half_window_mm", "mm", 450, 10, 2000,
          "improved: frames averaged over this much ground either side of the nozzle"),
    Param("vision_lag_ms", "ms", 358, 0, 5000,
          "improved: image to guidance, 42 ms latency + the Kalman filter's lag "
          "(1 - K) / K frames at 30 fps, K = 0.095 for R = 0.1, Q = 0.001"),
    Param("lead_ms", "ms", 30, 0, 1000, "improved: the target is taken this far ahead"),
    Param("boom_counts_per_mm_x10", "counts/mm x10", 40, 1, 10000,
          "Hall encoder of the actuator (HC1)"),
    Param("wheel_counts_per_m", "counts/m", 1000, 1, 32767, "vehicle speed encoder (HC2)"),
)

BOOM_STATUS_WORDS = (
    ("position_x10_mm", "mm x10", "boom position from the Hall encoder"),
    ("target_x10_mm", "mm x10", "position the loop drives to"),
    ("state", "code", "0 init, 1 tracking, 2 holding, 3 returning, 4 fault"),
    ("faults", "bits", "1 end limit switch, 2 guidance lost, 4 vehicle beyond the speed boundary"),
    ("speed_mm_s", "mm/s", "vehicle speed from its encoder"),
    ("accepted", "count", "guidance frames accepted"),
    ("replaced", "count", "distorted frames replaced by the previous one"),
    ("skipped", "count", "frame counters skipped"),
    ("repeated", "count", "frame counters repeated"),
)

class BoomParams(ParamBlock):
    """Validated boom parameter values (stored integers, as in V memory)."""

    TABLE = BOOM_PARAMS
    BASE = BOOM_PARAM_BASE
    KIND = "boom"
    CHOICES = {"controller": CONTROLLERS}
    RELATIONS = (("hold_ms", "<=", "lost_ms"),)
    __slots__ = tuple(p.name for p in BOOM_PARAMS)


#: the block as the program holds it (ST: TYPE BoomParamBlock : STRUCT ... END_STRUCT)
BoomParamBlock = ParamStruct.of(BoomParams, "BoomParamBlock")
