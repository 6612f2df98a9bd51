"""Soybean plant recognition and seedling avoidance (Ye et al., Agronomy 2023, 13, 2757).

Function blocks, each a VAR_INPUT / VAR_OUTPUT / VAR declaration and one body:

* :class:`RecordCounter` - formula (3) preprocessing and the record value c of formulas (5)-(7),
  for one sensor channel;
* :class:`SoybeanClassifier` - the diameter (c), height (formula (8), m) and spacing (formula
  (9), [a, b]) conditions, combined as one of the model variants;
* :class:`EncoderSpeed` - belt speed from the tacho-wheel counter;
* :class:`AvoidanceScheduler` - a first-in-first-out queue of plants in flight that opens the
  comb as each plant arrives at the weeding mechanism.

Positions are HSC0 counts (DINT). They are compared only through wrapped differences
(:func:`dint_diff`), so the counter's origin and its wrap-around change nothing.
"""

from __future__ import annotations

from plc.decl import (ARRAY, BOOL, DINT, INT, REAL, TIME, f32, function, host, idiv, imod,
                      wrap_dint)

__all__ = ["dint_diff", "RecordCounter", "SoybeanClassifier", "EncoderSpeed",
           "AvoidanceScheduler", "M_HEIGHT", "M_DIAMETER", "M_HEIGHT_DIAMETER",
           "M_UNOPTIMIZED", "M_OPTIMIZED", "M_ADAPTIVE", "WHY_BITS", "WHY_HEIGHT",
           "WHY_DIAMETER", "WHY_SPACING", "WHY_FIRST", "WHY_LEAF", "WHY_THIN", "WHY_UPPER_THIN",
           "WHY_TOO_CLOSE", "WHY_FORCED", "WHY_PLANT", "WHY_RETRACT", "WHY_CHAIN2", "WHY_THINNER",
           "WHY_OFF_GRID", "WHY_BORROWED",
           "DEC_RING"]

# model codes (plc.soybean_params.MODELS order)
M_HEIGHT, M_DIAMETER, M_HEIGHT_DIAMETER, M_UNOPTIMIZED, M_OPTIMIZED, M_ADAPTIVE = range(6)

# the classifier's decision word (``dec_why``): what held when a candidate was judged
WHY_HEIGHT = 1          # an upper detection within m matched (formula (8))
WHY_DIAMETER = 2        # c >= c_min (formulas (5)-(7))
WHY_SPACING = 4         # the spacing condition held (formula (9)); also set before the first
WHY_FIRST = 8           # no previous plant: the spacing condition does not apply yet
WHY_LEAF = 16           # leaf: c >= c_leaf (paper-optimized) or wider than a leaf (adaptive)
WHY_THIN = 32           # adaptive: the lower run is thinner than a stem
WHY_UPPER_THIN = 64     # adaptive: the matched upper run is thinner than a stem
WHY_TOO_CLOSE = 128     # adaptive: closer than a to the previous plant
WHY_FORCED = 256        # judged early: the candidate queue was full
WHY_PLANT = 512         # the decision: a plant (the comb opens for it)
WHY_RETRACT = 1024      # the plant before it was withdrawn (it sat off the grid)
WHY_CHAIN2 = 2048       # adaptive: it fits the plant before the previous one better
WHY_THINNER = 4096      # adaptive: a sample thinner at the upper beam than the previous plant
WHY_OFF_GRID = 8192     # adaptive: between the spacing windows, farther than a from the previous
WHY_BORROWED = 16384    # adaptive: its upper run is the one that vouched for the previous plant
#: bit -> name, in bit order (the data log, --explain and the docs read them from here)
WHY_BITS = ((WHY_HEIGHT, "height"), (WHY_DIAMETER, "diameter"), (WHY_SPACING, "spacing"),
            (WHY_FIRST, "first"), (WHY_LEAF, "leaf"), (WHY_THIN, "thin"),
            (WHY_UPPER_THIN, "upper_thin"), (WHY_TOO_CLOSE, "too_close"),
            (WHY_FORCED, "forced"), (WHY_PLANT, "plant"), (WHY_RETRACT, "retract"),
            (WHY_CHAIN2, "chain2"), (WHY_THINNER, "thinner"), (WHY_OFF_GRID, "off_grid"),
            (WHY_BORROWED, "borrowed"))
DEC_RING = 16           # decisions kept (dec_*[objects MOD 16])
# a call of AvoidanceScheduler from Python without spans (ST names every input)
NO_SPAN = (0, 0, 0, 0, 0)


@function
def dint_diff(a: DINT, b: DINT) -> DINT:
    """a - b in DINT arithmetic: the signed 32-bit difference, correct across a wrap."""
    return wrap_dint(a - b)


@function
def spacing_fits(d: DINT, a: DINT, b: DINT, s: DINT, skips: INT) -> BOOL:
    """Formula (9): a distance d from the previous plant lies in [a, b], or, bridging up to
    ``skips`` missed plants, in [a + k*s, b + k*s] for k <= skips."""
    k: INT = 0
    while k <= skips:
        if a + k * s <= d <= b + k * s:
            return True
        k += 1
    return False


class RecordCounter:
    """Formula (3) and the record value c (formulas (5)-(7)) for one ranging sensor.

    A record is in range (x = 1) when dmin <= d <= dmax; c counts consecutive in-range records
    whose distance changes by at most n from one to the next (sec. 2.3: "the record is 1 ... the
    next 10 ms within range ... raising the value to 2"). An out-of-range record clears c; a jump
    larger than n (a stray point of the sensor's settling, or another object) ends the run too,
    and the record after the jump starts the next run at c = 1. When a run ends, ``done`` pulses
    for one call with the run's final c, first and last positions and nearest distance.

    ``settle`` (ours, for the adaptive model fed at the interrupt rate): a single record that
    jumps by more than n from its neighbour run, with nothing in range on its other side, is a
    settling point of that run's edge (an integrating EM AE04 conversion that straddles the edge
    reads a distance between the stem and the out-of-range output): it extends the run instead
    of making a run of its own, and its distance is not the run's. A record after a jump is held
    for one call to see which it is, so a run reports ``done`` one call later; a burst of records
    that all jump from each other is one run. ``run_d_ok`` is FALSE (``settle``) for a run of fewer
    than three records: then no record need be a conversion that lay wholly on the object,
    and its distance is not known. ``first``
    is where the run in progress began (the classifier and the stuck-sensor check read it).
    """

    VAR_INPUT = {"d_mm": REAL, "ok": BOOL, "pos": DINT,
                 "d_min": REAL, "d_max": REAL, "n": REAL, "settle": BOOL}
    VAR_OUTPUT = {"x": BOOL, "c": INT, "first": DINT, "done": BOOL, "run_c": INT,
                  "run_first": DINT, "run_last": DINT, "run_d_mm": REAL, "run_d_ok": BOOL}
    VAR = {"d_prev": REAL, "prev_in": BOOL, "last": DINT, "d_near": REAL, "absorbed": BOOL,
           "held": BOOL, "held_pos": DINT, "held_d": REAL}

    __slots__ = ("d_min", "d_max", "n", "settle", "x", "c", "done", "run_c", "run_first",
                 "run_last", "run_d_mm", "run_d_ok", "d_prev", "prev_in", "first", "last",
                 "d_near", "absorbed", "held", "held_pos", "held_d")

    def __init__(self, d_min: float = 120.0, d_max: float = 280.0, n: float = 9.0,
                 settle: bool = False) -> None:
        self.d_min, self.d_max, self.n = d_min, d_max, n
        self.settle = settle
        self.x = False
        self.c = 0
        self.done = False
        self.run_c = 0
        self.run_first = 0
        self.run_last = 0
        self.run_d_mm = 0.0
        self.run_d_ok = True
        self.d_prev = 0.0
        self.prev_in = False
        self.first = 0
        self.last = 0
        self.d_near = 0.0
        self.absorbed = False   # the run took in settling points
        self.held = False
        self.held_pos = 0
        self.held_d = 0.0

    def _finish(self) -> None:
        self.done = True
        self.run_c = self.c
        self.run_first = self.first
        self.run_last = self.last
        self.run_d_mm = self.d_near
        # fed at the interrupt rate (settle), a run of fewer than 3 records may hold no
        # conversion whose integration window lay wholly on the stem (2.5 ms at 400 Hz, a
        # record every 2 ms): its distance is not known
        self.run_d_ok = not self.settle or self.c >= 3
        self.c = 0

    def _start(self, pos: DINT, d_mm: REAL) -> None:
        self.first = pos
        self.last = pos
        self.d_near = d_mm
        self.c = 1
        self.absorbed = False

    def __call__(self, d_mm: float, ok: bool, pos: int) -> bool:
        in_range: BOOL = ok and self.d_min <= d_mm <= self.d_max
        jump: BOOL = in_range and self.prev_in and abs(f32(self.d_prev - d_mm)) > self.n
        self.x = in_range
        self.done = False
        if self.held:
            # the record after a jump decides what the held record was
            self.held = False
            if not in_range:
                # the trailing settling point of the run before it
                self.last = self.held_pos
                self._finish()
            elif abs(f32(self.held_d - d_mm)) <= self.n:
                # a new object begins at the held record; a lone record just before it (a run
                # of one that took in nothing) was its leading settling point
                begin: DINT = self.first
                if self.c > 1 or self.absorbed:
                    self._finish()
                    begin = self.held_pos
                self._start(begin, min(self.held_d, d_mm))
                self.c = 2
                self.last = pos
            else:
                # another jump: the held record belongs to the run before it, and this one is
                # held in its turn (a burst of settling points around a narrow object)
                self.last = self.held_pos
                self.absorbed = True
                self.held = True
                self.held_pos = pos
                self.held_d = d_mm
        elif self.c > 0 and (not in_range or jump):
            if not in_range:
                self._finish()
            elif self.settle:
                self.held = True
                self.held_pos = pos
                self.held_d = d_mm
            else:
                # a jump larger than n (a stray point or another object) ends the run; this
                # record starts the next one
                self._finish()
                self._start(pos, d_mm)
        elif in_range:
            if self.c == 0:
                self._start(pos, d_mm)
            else:
                if self.c < 32767:
                    self.c += 1
                self.last = pos
                if d_mm < self.d_near:
                    self.d_near = d_mm
        self.prev_in = in_range
        self.d_prev = d_mm
        return self.x


class SoybeanClassifier:
    """The soybean plant recognition model (sec. 2.3) and its variants.

    A candidate is a finished run of the lower sensor, placed at the centre of the run.
    Conditions:

    * diameter: c >= c_min (2);
    * height (formula (8)): the upper sensor detected the same object: an upper run whose centre
      is within m of the candidate's. A candidate is judged once the belt has moved m past it and
      no upper run that could still match (nor a lower run that could be nearer to the same upper
      run) is in progress; each upper run vouches for one candidate, the nearest;
    * spacing (formula (9)): after the first plant, the distance to the previous plant lies in
      [a, b]; up to ``skips`` missed plants are bridged by the windows [a + k*s, b + k*s] with
      the nominal spacing s = (a + b) / 2, and a chain with no plant for longer than that
      restarts as before the first plant.

    Variants: ``height``: height; ``diameter``: diameter; ``height+diameter``: both;
    ``paper-unoptimized``: diameter, height and spacing; ``paper-optimized``: height and spacing
    with 1 <= c < c_leaf (the c = 1 rule and the leaf restriction); ``adaptive`` (ours, fed at
    the timed-interrupt rate): the run's travel length as diameter (D = v t, formula (4)),
    m widened by one sensor period of travel ``q_cnt``, a run wider than a leaf with the stem
    seen by the upper beam placing the plant at the upper detection (its comb window widened
    over the run; two runs at one depth a record apart that together are wider than a leaf
    count as one run, ``_push``), no plant closer than a to
    the previous one, and after the first plant the spacing condition (its windows reaching
    one sensor period of travel beyond b: two positions are known to q) or a proven stem
    width.

    The lower and upper record counters come in as their outputs (``l_*`` and ``u_*``): ``done``
    and the finished run (``run_*``), and the run in progress (``c``, ``first``). The plants
    decided in one call (at most the PEND waiting and one forced out by a full queue) are
    ``new_pos[0 .. n_new-1]``, each with ``new_early`` and ``new_late``: how much farther
    ahead of and behind its position the stem may stand (0, except for a plant the adaptive
    model placed at its upper detection behind a leaf-wide lower run: there the stem crosses
    the lower beam somewhere in that run, and a leaning stem's foot is not under its upper
    detection, so its comb window covers the run as well). Plant k is also kept at
    ``recent_pos[k MOD 8]``. A plant of an
    earlier call that a decision withdraws is reported by ``n_retract`` = 1 with its position at
    ``retract_pos[retracted MOD 4]`` (its comb window to be cancelled); a plant decided and
    withdrawn in the same call is taken off ``new_pos`` and counted among the rejected, not the
    plants (``plants`` counts the plants reported in ``new_pos``), so ``n_retract`` is never
    above 1.
    """

    VAR_INPUT = {
        "pos": DINT, "enable": BOOL, "q_cnt": DINT,
        "l_done": BOOL, "l_c": INT, "l_first": DINT, "l_run_c": INT, "l_run_first": DINT,
        "l_run_last": DINT, "l_run_d_mm": REAL, "l_run_d_ok": BOOL,
        "u_done": BOOL, "u_c": INT, "u_first": DINT, "u_run_first": DINT, "u_run_last": DINT,
        "u_run_d_mm": REAL, "u_run_d_ok": BOOL,
        # parameters (counts of HSC0, mm), set by the program from the V-memory block
        "model": INT, "m_cnt": DINT, "a_cnt": DINT, "b_cnt": DINT, "s_cnt": DINT, "skips": INT,
        "c_min": INT, "c_leaf": INT, "stem_min_cnt": DINT, "leaf_max_cnt": DINT,
        "upper_min_cnt": DINT, "dz_mm": REAL, "counts_per_mm": REAL,
    }
    # the counters an operator keeps across a restart (the rest starts afresh)
    RETAIN = ("plants", "objects", "rejected")
    VAR_OUTPUT = {"n_new": INT, "new_pos": ARRAY(5, DINT), "new_early": ARRAY(5, DINT),
                  "new_late": ARRAY(5, DINT), "objects": INT, "plants": INT,
                  "rejected": INT, "recent_pos": ARRAY(8, DINT), "n_retract": INT,
                  "retracted": INT, "retract_pos": ARRAY(4, DINT),
                  # decision k (k = objects) at [k MOD 16]: WHY_* bits, the position the
                  # plant was placed at, c, the lower run's travel, the matched upper run's
                  # travel (-1: none); last_why is the latest decision word
                  "dec_why": ARRAY(16, INT), "dec_pos": ARRAY(16, DINT), "dec_c": ARRAY(16, INT),
                  "dec_width": ARRAY(16, DINT), "dec_up_width": ARRAY(16, DINT),
                  "last_why": INT}
    VAR = {"pend_n": INT, "pend_c": ARRAY(4, INT), "pend_centre": ARRAY(4, DINT),
           "pend_first": ARRAY(4, DINT), "pend_last": ARRAY(4, DINT), "pend_d": ARRAY(4, REAL),
           "pend_dok": ARRAY(4, BOOL), "up_centre": ARRAY(4, DINT), "up_d": ARRAY(4, REAL),
           "up_dok": ARRAY(4, BOOL), "up_width": ARRAY(4, DINT), "up_valid": ARRAY(4, BOOL),
           "up_i": INT, "has_ref": BOOL, "ref_pos": DINT, "ref_strong": BOOL, "has_ref2": BOOL,
           "ref2_pos": DINT, "ref_up_w": DINT, "ref_up_c": DINT, "ref_lo_c": DINT,
           "ref_lo_d": REAL, "ref_lo_dok": BOOL}

    PEND = 4
    __slots__ = ("model", "m_cnt", "a_cnt", "b_cnt", "s_cnt", "skips", "c_min", "c_leaf",
                 "stem_min_cnt", "leaf_max_cnt", "n_new", "new_pos", "new_early",
                 "new_late", "objects", "plants",
                 "rejected", "pend_n", "pend_c", "pend_centre", "pend_first", "pend_last",
                 "pend_d", "pend_dok", "up_centre", "up_d", "up_dok", "up_width",
                 "upper_min_cnt", "dz_mm", "up_valid", "up_i", "has_ref", "ref_pos",
                 "ref_strong", "has_ref2", "ref2_pos", "ref_up_w", "ref_up_c", "ref_lo_c",
                 "ref_lo_d", "ref_lo_dok", "counts_per_mm",
                 "recent_pos", "retracted", "retract_pos", "n_retract", "dec_why", "dec_pos",
                 "dec_c", "dec_width", "dec_up_width", "last_why")

    def __init__(self, model: int = M_OPTIMIZED, m_cnt: int = 90, a_cnt: int = 700,
                 b_cnt: int = 1300, skips: int = 2, c_min: int = 2, c_leaf: int = 4,
                 stem_min_cnt: int = 39, leaf_max_cnt: int = 130) -> None:
        self.model = model
        self.m_cnt, self.a_cnt, self.b_cnt = m_cnt, a_cnt, b_cnt
        self.s_cnt = (a_cnt + b_cnt) // 2
        self.skips = skips
        self.c_min, self.c_leaf = c_min, c_leaf
        self.stem_min_cnt, self.leaf_max_cnt = stem_min_cnt, leaf_max_cnt
        self.n_new = 0
        self.new_pos = [0] * (self.PEND + 1)
        self.new_early = [0] * (self.PEND + 1)
        self.new_late = [0] * (self.PEND + 1)
        self.objects = 0
        self.plants = 0
        self.rejected = 0
        self.pend_n = 0
        self.pend_c = [0] * self.PEND
        self.pend_centre = [0] * self.PEND
        self.pend_first = [0] * self.PEND
        self.pend_last = [0] * self.PEND
        self.pend_d = [0.0] * self.PEND
        self.pend_dok = [True] * self.PEND
        self.up_centre = [0, 0, 0, 0]
        self.up_d = [0.0, 0.0, 0.0, 0.0]
        self.up_dok = [True, True, True, True]
        self.up_width = [0, 0, 0, 0]
        self.upper_min_cnt = 33
        self.dz_mm = 9.0
        self.up_valid = [False, False, False, False]
        self.up_i = 0
        self.has_ref = False
        self.ref_pos = 0
        self.ref_strong = False
        self.has_ref2 = False
        self.ref2_pos = 0
        self.ref_up_w = 0
        self.ref_up_c = 0
        self.ref_lo_c = 0
        self.ref_lo_d = 0.0         # the previous plant's lower run: its distance, known
        self.ref_lo_dok = False
        self.counts_per_mm = 10.0
        self.recent_pos = [0] * 8
        self.retracted = 0          # plants withdrawn (adaptive), retract_pos[k MOD 4]
        self.retract_pos = [0] * 4
        self.n_retract = 0
        self.dec_why = [0] * DEC_RING
        self.dec_pos = [0] * DEC_RING
        self.dec_c = [0] * DEC_RING
        self.dec_width = [0] * DEC_RING
        self.dec_up_width = [0] * DEC_RING
        self.last_why = 0

    def reset(self) -> None:
        """Forget candidates and upper detections (a sensor fault): nothing half-seen may make
        a plant later."""
        self.pend_n = 0
        k: INT = 0
        while k < 4:
            self.up_valid[k] = False
            k += 1

    # -- conditions -----------------------------------------------------------------------------
    def _spacing_ok(self, centre: DINT, tol: DINT) -> BOOL:
        """Formula (9) from the previous plant (TRUE before the first), its windows reaching
        ``tol`` beyond b."""
        return not self.has_ref or spacing_fits(dint_diff(centre, self.ref_pos), self.a_cnt,
                                                self.b_cnt + tol, self.s_cnt, self.skips)

    def _is_leaf(self, i: INT) -> BOOL:
        """Adaptive: lower run i is wider than a leaf (its first-to-last travel, which is its
        width less one sensor period of travel, the measurement's quantum)."""
        return (self.model == M_ADAPTIVE and
                dint_diff(self.pend_last[i], self.pend_first[i]) > self.leaf_max_cnt)

    def _too_thin(self, i: INT) -> BOOL:
        """Candidate i cannot meet a model that needs the diameter condition (c >= c_min): it is
        rejected without taking an upper detection (a stray point beside a stem, for instance,
        must not take the stem's upper detection away from it)."""
        return ((self.model == M_DIAMETER or self.model == M_HEIGHT_DIAMETER or
                 self.model == M_UNOPTIMIZED) and self.pend_c[i] < self.c_min)

    def _distance_to(self, i: INT, u: DINT, leaf: BOOL) -> DINT:
        """How far upper detection u lies from candidate i: from its centre, or for a
        leaf-wide run from its span (0 inside it: the stem may stand anywhere behind the leaf,
        at its edge too)."""
        d: DINT = 0
        if not leaf:
            d = abs(dint_diff(u, self.pend_centre[i]))
        elif dint_diff(u, self.pend_first[i]) < 0:
            d = dint_diff(self.pend_first[i], u)
        elif dint_diff(u, self.pend_last[i]) > 0:
            d = dint_diff(u, self.pend_last[i])
        return d

    def _height_match(self, m: DINT) -> INT:
        """The upper detection that vouches for the oldest candidate, else -1: the nearest one
        within m, unless a newer candidate is nearer to it. The adaptive model takes the widest
        upper detection within m and lets it vouch for every candidate within m (two objects
        that close are one opening of the comb, and the ambiguity must not cost the plant)."""
        leaf: BOOL = self._is_leaf(0)
        adaptive: BOOL = self.model == M_ADAPTIVE
        best: INT = -1
        best_d: DINT = m + 1
        d: DINT
        i: INT = 0
        while i < 4:
            if self.up_valid[i] and (not adaptive or leaf or
                                     not (self.up_dok[i] and self.pend_dok[0]) or
                                     abs(f32(self.up_d[i] - self.pend_d[0])) <= self.dz_mm):
                d = self._distance_to(0, self.up_centre[i], leaf)
                if adaptive:
                    # the widest upper run within m: a settling point or a weed beside the
                    # stem must not stand in for the stem's own upper run
                    if d <= m and (best < 0 or self.up_width[i] > self.up_width[best]):
                        best = i
                elif d < best_d:
                    best = i
                    best_d = d
            i += 1
        if best >= 0 and not adaptive:
            u: DINT = self.up_centre[best]
            j: INT = 1
            while j < self.pend_n:
                if not self._too_thin(j) and abs(dint_diff(u, self.pend_centre[j])) < best_d:
                    best = -1       # a newer candidate is nearer to this upper detection
                    break
                j += 1
        return best

    def _decide(self, height: BOOL, up_idx: INT, q_cnt: DINT, forced: BOOL,
                trial: BOOL) -> BOOL:
        """Judge the oldest candidate and drop it from the queue; what held is kept as the
        decision word ``dec_why[objects MOD 16]`` (WHY_* bits) beside the candidate's position,
        c and widths. ``trial``: judged early (see body); kept only if it withdraws the plant
        decided before it, else left in the queue unchanged. TRUE when it was decided."""
        c: INT = self.pend_c[0]
        centre: DINT = self.pend_centre[0]
        model: INT = self.model
        retract: BOOL = False
        strong: BOOL = False
        plant: BOOL = False
        why: INT = 0
        up_w: DINT = -1
        early: DINT = 0
        late: DINT = 0
        # the adaptive model knows each plant's position to half a sensor period of travel
        # (a run's centre), so the distance between two to one period q: formula (9)'s
        # windows reach q beyond b (a stem 130.0 mm behind the previous one measured 130.4
        # mm, seed 25). Not below a: there the weeds between two plants are many and a
        # plant off its place by 30 mm rare, and a candidate closer than a is judged against
        # the plant before it (the too-close branch below)
        tol: DINT = 0
        if model == M_ADAPTIVE:
            tol = q_cnt
        spacing: BOOL = self._spacing_ok(centre, tol)
        if model == M_HEIGHT:
            plant = height
        elif model == M_DIAMETER:
            plant = c >= self.c_min
        elif model == M_HEIGHT_DIAMETER:
            plant = height and c >= self.c_min
        elif model == M_UNOPTIMIZED:
            plant = height and spacing and c >= self.c_min
        elif model == M_OPTIMIZED:
            plant = height and spacing and c < self.c_leaf
        else:  # M_ADAPTIVE
            width: DINT = dint_diff(self.pend_last[0], self.pend_first[0]) + q_cnt
            leaf: BOOL = self._is_leaf(0)
            if leaf and height:
                centre = self.up_centre[up_idx]   # the stem is where the upper beam saw it
                spacing = self._spacing_ok(centre, tol)
                # ... and where it crosses the lower beam, somewhere in the leaf's run: a
                # leaning stem's foot lies nearer that crossing than the upper detection (seed
                # 720: 8.2 mm behind the foot, a lean of 2.8 deg, the comb 0.92-0.99 open)
                early = dint_diff(centre, self.pend_first[0])
                late = dint_diff(self.pend_last[0], centre)
                if early < 0:
                    early = 0
                if late < 0:
                    late = 0
            # D = v t (formula (4)): the run's travel; it is known to one sensor period of
            # travel q (a run of n samples spans n * q), so a run is surely thinner than a stem
            # only below stem_min - q
            thin_lo: BOOL = not leaf and width + q_cnt < self.stem_min_cnt
            thin_up: BOOL = False
            if height:
                # the stem thins with height, but a weed's stalk at the upper beam is thinner
                # still: the upper run's width is a second diameter condition
                thin_up = self.up_width[up_idx] + 2 * q_cnt < self.upper_min_cnt
            thin: BOOL = thin_lo or thin_up
            too_close: BOOL = self.has_ref and dint_diff(centre, self.ref_pos) < self.a_cnt
            # farther than a but in none of the spacing windows: a planting error past b, or
            # the plant after a missed one off its place
            off_grid: BOOL = self.has_ref and not spacing and not too_close
            in_chain: BOOL = self.has_ref and spacing
            # this one fits the grid of the plant before the previous one better than the
            # previous one does: the previous one was probably a weed just ahead of it
            chain2: BOOL = self.has_ref2 and (
                abs(dint_diff(centre, self.ref2_pos) - self.s_cnt) <
                abs(dint_diff(self.ref_pos, self.ref2_pos) - self.s_cnt))
            # against the previous plant at the upper beam, where a weed's stalk is thinnest
            # and no leaf hangs: a whole sensor period of travel (one sample) less or more.
            # A weed's stalk there (< 2.3 mm + beam) never gives more samples than a stem
            # (> 3.6 mm + beam), so neither test can take a stem for the weed of the two
            thinner: BOOL = False
            wider: BOOL = False
            borrowed: BOOL = False
            near_up: BOOL = False
            if height and self.has_ref:
                thinner = self.up_width[up_idx] + q_cnt <= self.ref_up_w
                wider = self.up_width[up_idx] >= self.ref_up_w + q_cnt
                # the upper run that vouched for the previous plant vouches for this one too:
                # one upper run is one stem, the lower run nearer to it (the other is a short
                # weed beside the stem, or its leaf: measured from the leaf run's own centre,
                # not from where its decision was placed)
                borrowed = self.up_centre[up_idx] == self.ref_up_c
                dx_new: DINT = abs(dint_diff(self.up_centre[up_idx], centre))
                dx_old: DINT = abs(dint_diff(self.up_centre[up_idx], self.ref_lo_c))
                near_up = dx_new < dx_old
                if (borrowed and self.up_dok[up_idx] and self.pend_dok[0] and
                        self.ref_lo_dok and self.counts_per_mm > 0.0):
                    # nearer in space, along the row and in depth, when all three distances
                    # are known: one stem shows at both beams a lean apart in both, a leaf
                    # hanging before or behind the stem at a depth of its own (seed 21: the
                    # leaf's run 2.8 mm from the upper run along the row but 12.6 mm deeper,
                    # the stem's 3.2 mm and 1.3 mm)
                    ex_new: REAL = f32(f32(float(dx_new)) / self.counts_per_mm)
                    ez_new: REAL = f32(self.up_d[up_idx] - self.pend_d[0])
                    ex_old: REAL = f32(f32(float(dx_old)) / self.counts_per_mm)
                    ez_old: REAL = f32(self.up_d[up_idx] - self.ref_lo_d)
                    near_up = (f32(f32(ex_new * ex_new) + f32(ez_new * ez_new)) <
                               f32(f32(ex_old * ex_old) + f32(ez_old * ez_old)))
            if not height or thin:
                plant = False
            elif not self.has_ref or spacing:
                plant = True
            elif off_grid:
                # a stem both beams confirm that is not thinner at the upper beam than the
                # previous plant is a plant off the grid (a seedling is not cut for standing
                # a few mm beyond b); a weed's stalk there is a sample thinner than a stem's
                plant = not leaf and not thinner
            elif borrowed:
                # this lower run is the stem if it is nearer than the previous plant to their
                # one upper run: then the previous one is withdrawn
                plant = too_close and not leaf and near_up
                retract = plant
            else:
                # closer than a to the previous plant: if that one was only a guess (no spacing
                # evidence) or this one fits the chain of the plant before it, keep both (the
                # comb opens for both: a weed let through beats a seedling cut), unless this
                # one is thinner at the upper beam than the previous one (then it is the weed)
                plant = too_close and not leaf and not thinner and (not self.ref_strong or
                                                                    chain2 or wider)
                # the previous one sits off the grid that this one continues, or was a guess
                # and is thinner than this one: it was a weed just ahead of the plant; withdraw
                # it (its comb window, if not open yet)
                retract = plant and (chain2 or wider)
            strong = (in_chain or chain2) and not leaf
            if leaf:
                why += WHY_LEAF
            if thin_lo:
                why += WHY_THIN
            if thin_up:
                why += WHY_UPPER_THIN
            if too_close:
                why += WHY_TOO_CLOSE
            if chain2:
                why += WHY_CHAIN2
            if thinner:
                why += WHY_THINNER
            if off_grid:
                why += WHY_OFF_GRID
            if borrowed:
                why += WHY_BORROWED
        if model != M_ADAPTIVE and c >= self.c_leaf:
            why += WHY_LEAF
        if height:
            why += WHY_HEIGHT
            up_w = self.up_width[up_idx]
        if c >= self.c_min:
            why += WHY_DIAMETER
        if spacing:
            why += WHY_SPACING
        if not self.has_ref:
            why += WHY_FIRST
        if forced:
            why += WHY_FORCED
        if plant:
            why += WHY_PLANT
        if retract:
            why += WHY_RETRACT
        # a trial (a candidate judged before m past it) is kept only as a withdrawal of the
        # plant decided in this call; else nothing changes and it waits for its time
        decided: BOOL = not trial or retract
        if decided:
            self.objects += 1
            k: INT = self.objects & 15
            self.dec_why[k] = why
            self.dec_pos[k] = centre
            self.dec_c[k] = c
            self.dec_width[k] = dint_diff(self.pend_last[0], self.pend_first[0])
            self.dec_up_width[k] = up_w
            self.last_why = why
            if plant:
                if model == M_ADAPTIVE:
                    self.ref_strong = strong
                if retract and self.n_new > 0:
                    # the plant withdrawn was decided in this same call (it is the last of
                    # new_pos): not queued yet, so it comes off the list (a cancel before the
                    # queueing would find nothing and its window would open for a weed). So a
                    # call reports at most one withdrawal: the one of a plant of an earlier call.
                    # Nor is it counted a plant: it goes over to the rejected, and this plant takes
                    # its place in recent_pos (a host that follows plants through recent_pos would
                    # otherwise record a plant that was never queued and never withdrawn)
                    self.n_new -= 1
                    self.plants -= 1
                    self.rejected += 1
                elif retract:
                    self.retracted += 1
                    self.retract_pos[self.retracted & 3] = self.ref_pos
                    self.n_retract += 1
                else:
                    self.has_ref2 = self.has_ref
                    self.ref2_pos = self.ref_pos
                self.has_ref = True
                self.ref_pos = centre
                self.ref_up_w = up_w
                self.ref_lo_c = self.pend_centre[0]
                self.ref_lo_d = self.pend_d[0]
                self.ref_lo_dok = self.pend_dok[0]
                if up_idx >= 0:
                    self.ref_up_c = self.up_centre[up_idx]
                self.plants += 1
                self.recent_pos[self.plants & 7] = centre
                self.new_pos[self.n_new] = centre
                self.new_early[self.n_new] = early
                self.new_late[self.n_new] = late
                self.n_new += 1
            else:
                self.rejected += 1
            if up_idx >= 0 and model != M_ADAPTIVE:
                self.up_valid[up_idx] = False  # an upper detection belongs to one object
            # drop the oldest candidate
            n: INT = self.pend_n - 1
            k: INT = 0
            while k < n:
                self.pend_c[k] = self.pend_c[k + 1]
                self.pend_centre[k] = self.pend_centre[k + 1]
                self.pend_first[k] = self.pend_first[k + 1]
                self.pend_last[k] = self.pend_last[k + 1]
                self.pend_d[k] = self.pend_d[k + 1]
                self.pend_dok[k] = self.pend_dok[k + 1]
                k += 1
            self.pend_n = n
        return decided

    def _push(self, run_c: INT, first: DINT, last: DINT, d_mm: REAL, d_ok: BOOL,
              q_cnt: DINT) -> None:
        """Queue the lower run that just finished as the newest candidate. Adaptive: a run at
        the depth of the newest candidate, begun no more than a sensor period of travel q
        after it ended (one record of something else between them, too short a crossing to
        make a run of its own: two records make one) and together with it wider than a leaf,
        is the rest of that candidate: one leaf seen either side of a stem in front of it
        (seed 727 at 0.8 m/s: a 31 mm leaf 34 mm behind its stem, seen as two runs of 14.4 mm
        1.6 mm apart, each narrower than a leaf, so neither was judged a leaf and neither
        matched the stem's upper run at the stem's depth)."""
        n: INT = self.pend_n
        k: INT = n - 1
        if (self.model == M_ADAPTIVE and n > 0 and d_ok and self.pend_dok[k] and
                dint_diff(first, self.pend_last[k]) <= q_cnt and
                dint_diff(last, self.pend_first[k]) > self.leaf_max_cnt and
                abs(f32(d_mm - self.pend_d[k])) <= self.dz_mm):
            self.pend_c[k] = self.pend_c[k] + run_c
            self.pend_last[k] = last
            self.pend_centre[k] = self.pend_first[k] + idiv(dint_diff(last, self.pend_first[k]),
                                                            2)
        else:
            self.pend_c[n] = run_c
            self.pend_first[n] = first
            self.pend_last[n] = last
            self.pend_centre[n] = first + idiv(dint_diff(last, first), 2)
            self.pend_d[n] = d_mm
            self.pend_dok[n] = d_ok
            self.pend_n = n + 1

    # -- body -----------------------------------------------------------------------------------
    @host
    def __call__(self, pos: int, lower: RecordCounter, upper: RecordCounter,
                 enable: bool = True, q_cnt: int = 0) -> int:
        """One call with the two record counters' outputs (a Python convenience)."""
        return self.body(pos, enable, q_cnt,
                         lower.done, lower.c, lower.first, lower.run_c, lower.run_first,
                         lower.run_last, lower.run_d_mm, lower.run_d_ok,
                         upper.done, upper.c, upper.first, upper.run_first, upper.run_last,
                         upper.run_d_mm, upper.run_d_ok)

    def body(self, pos, enable, q_cnt, l_done, l_c, l_first, l_run_c, l_run_first, l_run_last,
             l_run_d_mm, l_run_d_ok, u_done, u_c, u_first, u_run_first, u_run_last, u_run_d_mm,
             u_run_d_ok) -> int:
        self.n_new = 0
        self.n_retract = 0
        if not enable:
            self.reset()
            return self.n_new
        m: DINT = self.m_cnt + (q_cnt if self.model == M_ADAPTIVE else 0)
        if u_done:
            i: INT = self.up_i
            self.up_centre[i] = u_run_first + idiv(dint_diff(u_run_last, u_run_first), 2)
            self.up_d[i] = u_run_d_mm
            self.up_dok[i] = u_run_d_ok
            self.up_width[i] = dint_diff(u_run_last, u_run_first)
            self.up_valid[i] = True
            self.up_i = (i + 1) & 3
        if self.has_ref and dint_diff(pos, self.ref_pos) > (
                self.b_cnt + self.skips * self.s_cnt + m):
            self.has_ref = False  # the chain is lost: start again as before the first plant
        # a full queue: the oldest candidate is decided now, whatever is still in progress
        force: BOOL = l_done and self.pend_n == self.PEND
        if l_done and not force:
            self._push(l_run_c, l_run_first, l_run_last, l_run_d_mm, l_run_d_ok, q_cnt)
        reach: DINT
        idx: INT
        early: BOOL
        leaf: BOOL
        trial: BOOL
        while self.pend_n > 0:
            idx = -1
            trial = False
            if force or not (self.model == M_DIAMETER or self._too_thin(0)):
                early = False
                leaf = self._is_leaf(0)
                if not force:
                    reach = self.pend_last[0] if leaf else self.pend_centre[0]
                    if (u_c > 0 and dint_diff(u_first, reach) <= m or
                            # (above: an upper run that may still match is in progress;
                            # below: a lower run that may be nearer to the same upper run)
                            l_c > 0 and dint_diff(l_first, reach) <= 2 * m):
                        break
                    # adaptive: a candidate behind a plant, once an upper run within m vouches
                    # for it, is judged now, before m past it (a trial): if it is the stem of
                    # the two (closer than a, and nearer to their one upper run, or wider
                    # there, or on the grid the plant is off), the plant is withdrawn: before
                    # its window is queued if it was decided in this call, else before the
                    # window opens if it has not yet (at 0.8 m/s the front one's window opens
                    # about 26 mm after its centre, before the one behind has travelled m past
                    # its own: a withdrawal then came too late, and the comb opened for a weed
                    # just ahead of a stem). Any other verdict is not kept: it waits for its
                    # time, as a wider upper run of its own may still come. (Until session 26
                    # only a candidate that shared the upper run of a plant decided in the
                    # same call was judged early.)
                    early = dint_diff(pos, reach) <= m
                    if early and not leaf and not (self.model == M_ADAPTIVE and self.has_ref):
                        break
                idx = self._height_match(m)
                if early and leaf:
                    # adaptive: a leaf-wide run with an upper run within it is judged as soon
                    # as it has ended: the stem stands behind the leaf, where that upper run
                    # saw it, and the window spans the run (at 0.8 m/s, m past the end of a
                    # long leaf in front of its stem is too late for the comb to open fully
                    # before the stem: seed 927); a stem beyond the leaf's end shows the lower
                    # beam a run of its own. Else it waits (a leaf withdraws no plant: never a
                    # trial)
                    if not (idx >= 0 and dint_diff(self.up_centre[idx], self.pend_first[0]) >= 0
                            and dint_diff(self.pend_last[0], self.up_centre[idx]) >= 0):
                        break
                    early = False
                if early:
                    if not idx >= 0:
                        break
                    trial = True
            decided: BOOL = self._decide(idx >= 0, idx, q_cnt, force, trial)
            if not decided:
                break
            if force:
                force = False
                self._push(l_run_c, l_run_first, l_run_last, l_run_d_mm, l_run_d_ok, q_cnt)
        return self.n_new


class EncoderSpeed:
    """Belt speed from HSC0 over the last ``window`` scans (speed wheel feedback, sec. 2.1.2);
    ``window`` is at most HIST."""

    HIST = 10
    VAR_INPUT = {"hc": DINT, "now": TIME, "counts_per_mm": REAL, "window": INT}
    VAR_OUTPUT = {"mm_per_s": REAL}
    VAR = {"hist_c": ARRAY(10, DINT), "hist_t": ARRAY(10, TIME), "i": INT, "filled": INT}
    __slots__ = ("counts_per_mm", "window", "hist_c", "hist_t", "i", "filled", "mm_per_s")

    def __init__(self, counts_per_mm: float = 10.0, window: int = 10) -> None:
        if not 1 <= window <= self.HIST:
            raise ValueError(f"window must be 1..{self.HIST} scans, got {window!r}")
        self.counts_per_mm = counts_per_mm
        self.window = window
        self.hist_c = [0] * self.HIST
        self.hist_t = [0] * self.HIST
        self.i = 0
        self.filled = 0
        self.mm_per_s = 0.0

    def __call__(self, hc: int, now: int) -> float:
        slot: INT = self.i
        j: INT = slot if self.filled == self.window else 0   # the oldest sample kept
        dt: TIME
        if self.filled > 0:
            dt = now - self.hist_t[j]
            if dt > 0:
                self.mm_per_s = f32(f32(f32(f32(float(dint_diff(hc, self.hist_c[j]))) /
                                            self.counts_per_mm) * 1000.0) / f32(float(dt)))
        self.hist_c[slot] = hc
        self.hist_t[slot] = now
        self.i = imod(slot + 1, self.window)
        if self.filled < self.window:
            self.filled += 1
        return self.mm_per_s


class AvoidanceScheduler:
    """Opens the comb when each recognised plant reaches the weeding mechanism.

    A plant recognised at position p (counts, where its stem crossed the sensor line) reaches the
    comb at p + L. The comb must be fully open before the stem enters the comb's zone and stay
    open until it has left it: open at p + L - zone - margin - v * (t_open + t_out + t_link),
    close at p + L + zone + margin, where t_out (``scan_ms``) is how late the command may go out
    (one scan, or one interrupt period where INT0 writes it) and t_link (``latency_ms``) how long
    it takes to reach the servo drive. Plants wait in a first-in-first-out queue (several may be in flight at
    once); the comb is open while any queued window covers the current position. A full queue
    sets ``overflow``, which the program treats as a fault (comb open).

    ``new_early[k]`` and ``new_late[k]`` widen plant k's window by as much ahead and behind
    (where the classifier knows the stem's position only to a span: SoybeanClassifier).

    ``cancel`` withdraws the plant queued as ``cancel_pos`` (see :meth:`cancel`).
    """

    SIZE = 16
    VAR_INPUT = {"n_new": INT, "new_pos": ARRAY(5, DINT), "pos": DINT, "speed_mm_s": REAL,
                 "cancel_now": BOOL, "cancel_pos": DINT, "new_early": ARRAY(5, DINT),
                 "new_late": ARRAY(5, DINT),
                 # parameters
                 "L_cnt": DINT, "zone_cnt": DINT, "margin_cnt": DINT, "open_ms": INT,
                 "lag_ms": INT, "scan_ms": INT, "latency_ms": INT, "counts_per_mm": REAL}
    VAR_OUTPUT = {"comb_open": BOOL, "count": INT, "overflow": BOOL, "overflows": INT,
                  "served": INT, "cancelled": INT,
                  # the plant (its new_pos) whose window cancel k withdrew, at [k MOD 4]
                  "cancel_id": ARRAY(4, DINT)}
    VAR = {"q_open": ARRAY(16, DINT), "q_close": ARRAY(16, DINT), "q_plant": ARRAY(16, DINT),
           "q_id": ARRAY(16, DINT), "head": INT}
    __slots__ = ("L_cnt", "zone_cnt", "margin_cnt", "open_ms", "lag_ms", "scan_ms",
                 "latency_ms", "counts_per_mm", "q_open", "q_close", "q_plant", "q_id", "head", "count",
                 "comb_open", "overflow", "overflows", "served", "cancelled", "cancel_id")

    def __init__(self, L_cnt: int = 1000, zone_cnt: int = 200, margin_cnt: int = 80,
                 open_ms: int = 60, lag_ms: int = 5, counts_per_mm: float = 10.0,
                 scan_ms: int = 10, latency_ms: int = 0) -> None:
        self.L_cnt, self.zone_cnt, self.margin_cnt = L_cnt, zone_cnt, margin_cnt
        self.open_ms = open_ms
        self.latency_ms = latency_ms
        self.lag_ms = lag_ms
        self.scan_ms = scan_ms
        self.counts_per_mm = counts_per_mm
        self.q_open = [0] * self.SIZE
        self.q_close = [0] * self.SIZE
        self.q_plant = [0] * self.SIZE
        self.q_id = [0] * self.SIZE
        self.cancelled = 0
        self.cancel_id = [0] * 4
        self.head = 0
        self.count = 0
        self.comb_open = False
        self.overflow = False
        self.overflows = 0
        self.served = 0

    @host
    def cancel(self, plant_pos: int, pos: int) -> bool:
        """Withdraw the queued plant recognised at ``plant_pos`` if its window has not opened
        yet (an opened window is left to run: the comb never closes on a plant). In a scan the
        program does this with the inputs ``cancel_now`` and ``cancel_pos``."""
        return self._withdraw(plant_pos, pos)

    def _withdraw(self, plant_pos: DINT, at: DINT) -> BOOL:
        found: BOOL = False
        j: INT = 0
        i: INT
        while j < self.count and not found:
            i = imod(self.head + j, self.SIZE)
            # (a cancelled window is empty, q_open = q_close: it is not cancelled twice)
            if (self.q_id[i] == plant_pos and dint_diff(at, self.q_open[i]) < 0
                    and self.q_open[i] != self.q_close[i]):
                self.q_open[i] = self.q_close[i]   # an empty window: it never opens
                self.cancelled += 1
                self.cancel_id[self.cancelled & 3] = plant_pos
                found = True
            j += 1
        return found

    def __call__(self, n_new: int, new_pos: list[int], pos: int, speed_mm_s: float,
                 cancel_now: bool = False, cancel_pos: int = 0,
                 new_early: list[int] = NO_SPAN, new_late: list[int] = NO_SPAN) -> bool:
        found: BOOL
        if cancel_now:
            found = self._withdraw(cancel_pos, pos)
        v_cnt_ms: REAL
        p: DINT
        lead: DINT
        tail: INT
        k: INT = 0
        while k < n_new:
            if self.count >= self.SIZE:
                self.overflow = True
                self.overflows += 1     # plants the queue had no room for
            else:
                v_cnt_ms = f32(f32(max(speed_mm_s, 0.0) / 1000.0) * self.counts_per_mm)
                p = new_pos[k] - int(f32(v_cnt_ms * self.lag_ms))  # where the stem really was
                # the command goes out at the first scan (or INT0) past open_at: one scan of
                # travel early, and reaches the servo latency_ms later
                lead = self.zone_cnt + self.margin_cnt + int(
                    f32(v_cnt_ms * (self.open_ms + self.scan_ms + self.latency_ms)))
                tail = imod(self.head + self.count, self.SIZE)
                self.q_plant[tail] = p
                self.q_id[tail] = new_pos[k]
                self.q_open[tail] = p + self.L_cnt - lead - new_early[k]
                self.q_close[tail] = p + self.L_cnt + self.zone_cnt + self.margin_cnt + \
                    new_late[k]
                self.count += 1
            k += 1
        # retire plants that have passed, oldest first
        while self.count > 0 and dint_diff(pos, self.q_close[self.head]) >= 0:
            self.head = imod(self.head + 1, self.SIZE)
            self.count -= 1
            self.served += 1
        opened: BOOL = False
        j: INT = 0
        i: INT
        while j < self.count and not opened:
            i = self.head + j                  # (head < SIZE and j < count <= SIZE)
            if i >= self.SIZE:
                i -= self.SIZE
            # (a window is retired only from the head, so one that a longer window ahead of
            # it outlasted is checked against its own close as well)
            if dint_diff(pos, self.q_open[i]) >= 0 and dint_diff(pos, self.q_close[i]) < 0:
                opened = True
            j += 1
        self.comb_open = opened
        return self.comb_open
