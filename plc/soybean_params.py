"""The soybean program's parameter block: one table, used by the program, the simulator, the
Modbus map and the docs.

Every parameter lives in V memory as a signed INT (VW) in the unit its name says; values with
decimals are stored scaled (``_x10``, ``_x1000``...). The block starts at ``PARAM_BASE`` (VW1000)
and the words follow in table order. The defaults are the paper's (Ye et al. 2023) where it gives
one; the source column says where each comes from.
"""

from __future__ import annotations

from plc.params import Param, ParamBlock, ParameterError, ParamStruct

__all__ = ["Param", "PARAMS", "PARAM_BASE", "ParameterError", "SoybeanParams", "MODELS",
           "MODEL_CODES", "STATUS_BASE", "STATUS_WORDS", "SoybeanParamBlock"]


#: the classifier variants; the INT code selects one in V memory
MODELS = ("height", "diameter", "height+diameter", "paper-unoptimized", "paper-optimized",
          "adaptive")
MODEL_CODES = {name: i for i, name in enumerate(MODELS)}

PARAM_BASE = 1000  # VW1000: first word of the parameter block

PARAMS: tuple[Param, ...] = (
    Param("model", "code", MODEL_CODES["paper-optimized"], 0, len(MODELS) - 1,
          "0 height, 1 diameter, 2 height+diameter, 3 paper-unoptimized, 4 paper-optimized "
          "(sec. 2.3, Tables 4-5), 5 adaptive (ours)"),
    Param("d_min_mm", "mm", 120, 50, 400, "BL-200NMZ range 120-280 mm (sec. 2.1.1), d_min of formula (3)"),
    Param("d_max_mm", "mm", 280, 50, 400, "BL-200NMZ range 120-280 mm, d_max of formula (3)"),
    Param("n_mm", "mm", 9, 0, 100, "n = 9 of formula (3): largest jump between two records"),
    Param("m_mm", "mm", 9, 0, 100, "m = 9 mm of formula (8): height condition"),
    Param("spacing_a_mm", "mm", 70, 0, 1000, "a = 7 cm of formula (9)"),
    Param("spacing_b_mm", "mm", 130, 0, 1000,
          "b = 13 cm of formula (9) (adaptive: the window reaches one sensor period of travel "
          "beyond it)"),
    Param("spacing_skips", "plants", 2, 0, 10,
          "ours: missed plants the spacing chain may bridge (nominal spacing (a+b)/2)"),
    Param("c_min", "records", 2, 1, 100, "diameter condition c >= 2 (sec. 2.3)"),
    Param("c_leaf", "records", 4, 2, 100, "leaf restriction c < 4 at 0.3 m/s (Figure 15)"),
    Param("sensor_to_comb_mm", "mm", 100, 10, 2000,
          "100 mm from the sensors to the weeding mechanism (Figure 5)"),
    Param("comb_zone_mm", "mm", 10, 0, 200,
          "ours: half length of the comb's passage zone along the row"),
    Param("comb_margin_mm", "mm", 10, 0, 200,
          "ours: extra clearance before and after a plant (stem lean, position error)"),
    Param("sensor_lag_ms", "ms", 5, 0, 100,
          "ours: age of a record: 1.5 ms response + half a 4 ms sample + half a 2.5 ms conversion"),
    Param("servo_open_ms", "ms", 60, 0, 1000, "ours: servo time from closed to fully open"),
    Param("sensor_sample_ms", "ms", 4, 1, 100,
          "BL-200NMZ sampling period 4 ms without averaging (sec. 2.1.1)"),
    Param("interrupt_ms", "ms", 2, 1, 255,
          "adaptive (ours): timed interrupt 0 period (SMB34); INT0 samples AIW16/AIW18 and HC0, "
          "classifies and writes Q0.0"),
    Param("counts_per_m", "counts/m", 10000, 100, 32767,
          "tacho wheel: 500 ppr x4 on a 200 mm wheel = 10000 counts per metre"),
    Param("stuck_mm", "mm", 45, 10, 2000,
          "ours: an in-range run longer than this (wider than any leaf) is a blocked or stuck "
          "sensor; fail-safe up to v = (L - stuck - zone - margin) / (servo_open + scan)"),
    Param("wire_break_raw", "raw", 4976, 0, 27648,
          "ours: raw below 3.6 mA (0-20 mA range) cannot come from a 4-20 mA sensor: broken wire"),
    Param("fault_hold_mm", "mm", 150, 0, 5000,
          "ours: travel the comb stays open after a fault clears (sensor-to-comb distance + margin)"),
    Param("cal_slope_x1e7", "cm/count x1e7", 7239, 1, 32767,
          "formula (1): d_cm = 0.0007239 * raw + 8.005"),
    Param("cal_intercept_x1000", "cm x1000", 8005, -32768, 32767, "formula (1) intercept"),
    Param("stem_min_x10_mm", "mm x10", 42, 0, 500,
          "adaptive (ours): run width (D = v t) between a weed stalk (< 3 mm + beam) and a stem"),
    Param("upper_min_x10_mm", "mm x10", 37, 0, 500,
          "adaptive (ours): upper-beam run width between a weed's stalk and a soybean stem"),
    Param("leaf_max_x10_mm", "mm x10", 150, 10, 2000,
          "adaptive (ours): wider than this on the lower beam is a leaf, not a stem"),
    Param("dz_mm", "mm", 15, 0, 100,
          "adaptive (ours): largest difference between the two beams' distances of one stem: "
          "a stem leaning up to 8 deg across the row over the 100 mm between the beams"),
    Param("servo_latency_ms", "ms", 2, 0, 100,
          "ours: from the comb command (Q0.0) to the servo drive acting on it (its RS485 link, "
          "sec. 2.1.3); the comb window opens this much earlier"),
)

#: status words the program writes after the parameter block (read-only to clients)
STATUS_BASE = 1100  # VW1100: first status word
STATUS_WORDS = (
    ("plants", "count", "plants recognised since start (wraps at 32767)"),
    ("objects", "count", "objects seen on the lower beam since start"),
    ("rejected", "count", "objects rejected as weeds"),
    ("faults", "bits", "fault bits: 1 lower wire break/overflow, 2 upper wire break/overflow, "
                       "4 lower stuck, 8 upper stuck, 16 avoidance queue full"),
    ("fault_events", "count", "fault onsets since start"),
    ("speed_mm_s", "mm/s", "belt speed from the tacho-wheel encoder"),
    ("lower_c", "records", "record value c of the lower sensor (formula (7))"),
    ("upper_c", "records", "record value c of the upper sensor"),
    ("lower_d_x10_mm", "mm x10", "lower distance of the last record"),
    ("upper_d_x10_mm", "mm x10", "upper distance of the last record"),
    ("queue", "plants", "plants in flight between sensors and comb"),
    ("comb_cmd", "bool", "comb open command (also Q0.0)"),
    ("last_decision", "bits", "the classifier's latest decision word: 1 height, 2 diameter, "
                              "4 spacing, 8 first plant, 16 leaf, 32 thin (lower), 64 thin "
                              "(upper), 128 too close, 256 forced by a full queue, 512 plant, "
                              "1024 previous plant withdrawn, 2048 fits the plant before, "
                              "4096 thinner at the upper beam than the plant before, "
                              "8192 off the spacing grid, 16384 its upper run vouched for "
                              "the plant before"),
)


class SoybeanParams(ParamBlock):
    """Validated soybean parameter values (stored integers, as in V memory)."""

    TABLE = PARAMS
    BASE = PARAM_BASE
    KIND = "soybean"
    CHOICES = {"model": MODELS}
    RELATIONS = (("d_min_mm", "<", "d_max_mm"), ("spacing_a_mm", "<=", "spacing_b_mm"),
                 ("c_min", "<", "c_leaf"))
    __slots__ = tuple(p.name for p in PARAMS)

    @property
    def model_name(self) -> str:
        return MODELS[self.model]


#: the block as the program holds it (ST: TYPE SoybeanParamBlock : STRUCT ... END_STRUCT)
SoybeanParamBlock = ParamStruct.of(SoybeanParams, "SoybeanParamBlock")
