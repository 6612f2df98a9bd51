"""Independent reference models of the IEC FBs, written over whole input traces.

They describe each FB's output at scan k from the trace up to k (runs of TRUE/FALSE, edge counts,
elapsed time since an edge), not as a step function with a STATE variable, so that they share
no code and no structure with plc/iec.py. Time ``now`` must not decrease along a trace.
"""

from __future__ import annotations


def _run_start(values: list[bool], k: int) -> int:
    """First index j of the run of equal values ending at k."""
    j = k
    while j > 0 and values[j - 1] == values[k]:
        j -= 1
    return j


def ton_ref(ins: list[bool], nows: list[int], pt: int) -> list[tuple[bool, int]]:
    out = []
    for k, x in enumerate(ins):
        if not x:
            out.append((False, 0))
            continue
        j = _run_start(ins, k)
        if j == k:
            out.append((False, 0))
        else:
            elapsed = nows[k] - nows[j]
            out.append((elapsed >= pt, min(elapsed, pt)))
    return out


def tof_ref(ins: list[bool], nows: list[int], pt: int) -> list[tuple[bool, int]]:
    out = []
    for k, x in enumerate(ins):
        if x:
            out.append((True, 0))
            continue
        j = _run_start(ins, k)
        if j == 0:  # never been TRUE yet: nothing to delay
            out.append((False, 0))
        elif j == k:
            out.append((True, 0))
        else:
            elapsed = nows[k] - nows[j]
            out.append((elapsed < pt, min(elapsed, pt)))
    return out


def tp_ref(ins: list[bool], nows: list[int], pt: int) -> list[tuple[bool, int]]:
    """A pulse starts at a rising edge seen while idle; it lasts until PT has elapsed (at least
    the start scan); afterwards the timer is idle again from the first scan (at or after the
    end) at which IN is FALSE. Retriggers while pulsing or waiting are ignored."""
    n = len(ins)
    out: list[tuple[bool, int]] = [(False, 0)] * n
    k = 0
    while k < n:
        rising = ins[k] and (k == 0 or not ins[k - 1])
        if not rising:
            k += 1
            continue
        start = k
        out[start] = (True, 0)
        e = start + 1
        while e < n and nows[e] - nows[start] < pt:
            out[e] = (True, nows[e] - nows[start])
            e += 1
        if e >= n:
            break
        # pulse over at scan e: ET holds PT until IN is FALSE
        f = e
        while f < n and ins[f]:
            out[f] = (False, pt)
            f += 1
        if f < n:
            out[f] = (False, 0)  # IN FALSE: back to idle in this same scan
        k = f + 1
    return out


def _rising(values: list[bool]) -> list[bool]:
    return [v and (i == 0 or not values[i - 1]) for i, v in enumerate(values)]


def ctu_ref(cu: list[bool], r: list[bool], pv: int) -> list[tuple[bool, int]]:
    edges = _rising(cu)
    out = []
    for k in range(len(cu)):
        if r[k]:
            cv = 0
        else:
            last_reset = max((i for i in range(k) if r[i]), default=-1)
            n = sum(edges[last_reset + 1:k + 1])
            cv = min(max(pv, 0), n)
        out.append((cv >= pv, cv))
    return out


def ctd_ref(cd: list[bool], ld: list[bool], pv: int) -> list[tuple[bool, int]]:
    edges = _rising(cd)
    out = []
    for k in range(len(cd)):
        last_load = max((i for i in range(k + 1) if ld[i]), default=None)
        if last_load is None:
            cv = 0
        else:
            n = sum(edges[last_load + 1:k + 1])
            cv = pv - min(n, max(pv, 0))
        out.append((cv <= 0, cv))
    return out


def ctud_ref(cu: list[bool], cd: list[bool], r: list[bool], ld: list[bool],
             pv: int) -> list[tuple[bool, bool, int]]:
    """IEC 61131-3 (2nd ed.), the up-down counter CTUD in words: R resets CV to 0, LD loads
    PV (R wins when both are TRUE); otherwise a rising edge of CU counts CV up unless CV has
    reached PV, a rising edge of CD counts it down unless CV has reached 0, and when both
    edges come in the same scan nothing happens. QU is CV >= PV, QD is CV <= 0.

    Told over the trace: CV at scan k starts from the last scan j <= k at which R or LD was
    TRUE (0 or PV; 0 before any) and walks the lone edges after j, each step stopping at its
    bound."""
    up, down = _rising(cu), _rising(cd)
    n = len(cu)
    anchors = [j for j in range(n) if r[j] or ld[j]]
    # the trace in segments: before the first anchor (from 0), then one from each anchor on
    starts = ([0] if not anchors or anchors[0] > 0 else []) + anchors
    ends = starts[1:] + [n]
    out: list[tuple[bool, bool, int]] = []
    for a, b in zip(starts, ends):
        anchored = r[a] or ld[a]
        value = 0 if not anchored or r[a] else pv
        for i in range(a, b):
            if i > a or not anchored:
                step = int(up[i]) - int(down[i])      # a lone edge: +1 or -1; both: 0
                ceiling, floor = max(value, pv), min(value, 0)   # a bound is never crossed
                value = min(value + step, ceiling) if step >= 0 else max(value + step, floor)
            out.append((value >= pv, value <= 0, value))
    return out


def sr_ref(s1: list[bool], r: list[bool]) -> list[bool]:
    """Q1 is TRUE at k if S1 was TRUE at some scan j <= k with no R-only scan after it."""
    out = []
    for k in range(len(s1)):
        last_set = max((i for i in range(k + 1) if s1[i]), default=None)
        if last_set is None:
            out.append(False)
        else:
            out.append(not any(r[i] and not s1[i] for i in range(last_set + 1, k + 1)))
    return out


def rs_ref(s: list[bool], r1: list[bool]) -> list[bool]:
    """Q1 is TRUE at k if S was TRUE at some scan j <= k and R1 was FALSE from j to k."""
    out = []
    for k in range(len(s)):
        last_reset = max((i for i in range(k + 1) if r1[i]), default=-1)
        out.append(any(s[i] for i in range(last_reset + 1, k + 1)))
    return out
