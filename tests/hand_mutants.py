"""The one-line bugs of issue 10, each applied to a copy of the tree and run against the fast
tests of plc/: every one must fail at least one of them.

    python -m tests.hand_mutants [--json]
    python -m tests.hand_mutants --mutmut NAME... [--json]

Each row: the file, the change, and the first test that failed (or SURVIVED). The copy lives
in a temporary folder; the working tree is never touched. ``--mutmut`` takes mutants of the
last `make mutation` run (their names as `mutmut show` and docs/testing.md give them) instead:
`mutmut apply` writes each into the copy, and the same fast tests run on it.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: (what, file, the original line's text, the bug)
MUTANTS = [
    ("RecordCounter's jump test > n made >= n", "plc/soybean.py",
     "abs(f32(self.d_prev - d_mm)) > self.n", "abs(f32(self.d_prev - d_mm)) >= self.n"),
    ("the upper-sensor stuck fault bit never set", "plc/soybean_program.py",
     "            now_faults += FAULT_UPPER_STUCK\n", "            pass\n"),
    ("the avoidance-queue overflow fault never set", "plc/soybean_program.py",
     "            now_faults += FAULT_QUEUE\n", "            pass\n"),
    ("the boom's too-fast fault never set", "plc/boom_program.py",
     "            now_faults += FAULT_TOO_FAST\n", "            pass\n"),
    ("the scheduler's sensor-lag correction with the wrong sign", "plc/soybean.py",
     "p = new_pos[k] - int(f32(v_cnt_ms * self.lag_ms))",
     "p = new_pos[k] + int(f32(v_cnt_ms * self.lag_ms))"),
    ("dint_diff without its wrap", "plc/soybean.py",
     "return wrap_dint(a - b)", "return a - b"),
]

#: the fast tests of plc/: mutmut's test selection in pyproject.toml; ``--origin-properties``
#: runs only the properties that claim independence from the encoder origin
with open(ROOT / "pyproject.toml", "rb") as _f:
    FAST_TESTS = tomllib.load(_f)["tool"]["mutmut"]["pytest_add_cli_args_test_selection"]
ORIGIN_PROPERTIES = ["tests/test_soybean_fbs.py::test_encoder_speed_is_origin_and_wrap_free",
                     "tests/test_soybean_fbs.py::test_scheduler_opens_for_every_plant_in_order",
                     "tests/test_soybean_program.py::"
                     "test_results_do_not_depend_on_the_encoder_origin"]


def _copy_tree(work: Path, with_mutants: bool = False) -> None:
    for part in ("plc", "host", "sim", "tests"):
        shutil.copytree(ROOT / part, work / part,
                        ignore=shutil.ignore_patterns("__pycache__", ".hypothesis"))
    shutil.copy(ROOT / "pyproject.toml", work / "pyproject.toml")
    if with_mutants:
        if not (ROOT / "mutants" / "plc").is_dir():
            raise SystemExit("no mutants/ here: run `make mutation` first")
        shutil.copytree(ROOT / "mutants" / "plc", work / "mutants" / "plc")


def _fast_tests(work: Path, tests: list[str], first_only: bool) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pytest", "-q", *(["-x"] if first_only else []),
                           "-p", "no:cacheprovider", "-p", "no:xdist", *tests], cwd=work,
                          capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(work),
                               "HYPOTHESIS_PROFILE": "mutation"})


def _failed(p: subprocess.CompletedProcess) -> list[str]:
    return [ln.split()[1] for ln in p.stdout.splitlines() if ln.startswith("FAILED")]


def run_mutmut(name: str, tests: list[str]) -> dict:
    """A mutant of the last mutation run, applied to a copy of the tree."""
    with tempfile.TemporaryDirectory(prefix="fieldplc-mutant-") as tmp:
        work = Path(tmp)
        _copy_tree(work, with_mutants=True)
        mutmut = Path(sys.executable).with_name("mutmut")
        a = subprocess.run([str(mutmut), "apply", name], cwd=work, capture_output=True,
                           text=True)
        if a.returncode != 0:
            raise SystemExit(f"mutmut apply {name} failed: {a.stderr.strip() or a.stdout}")
        changed = subprocess.run(["diff", "-r", str(ROOT / "plc"), str(work / "plc"),
                                  "-x", "__pycache__"], capture_output=True, text=True).stdout
        p = _fast_tests(work, tests, True)
    change = " / ".join(ln[2:].strip() for ln in changed.splitlines() if ln[:2] in ("< ", "> "))
    failed = _failed(p)
    return {"mutant": name, "change": change, "killed": p.returncode != 0,
            "failed": failed[0] if failed else None}


def run_one(what: str, path: str, old: str, new: str, tests: list[str],
            first_only: bool = True) -> dict:
    with tempfile.TemporaryDirectory(prefix="fieldplc-mutant-") as tmp:
        work = Path(tmp)
        _copy_tree(work)
        target = work / path
        src = target.read_text()
        if src.count(old) != 1:
            raise SystemExit(f"{path}: the line {old.strip()!r} is not there once: update "
                             f"tests/hand_mutants.py")
        target.write_text(src.replace(old, new))
        p = _fast_tests(work, tests, first_only)
    failed = _failed(p)
    return {"mutant": what, "file": path, "change": f"{old.strip()} -> {new.strip()}",
            "killed": p.returncode != 0, "failed": failed if not first_only else
            (failed[0] if failed else None)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.hand_mutants", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true", help="one JSON line per mutant")
    ap.add_argument("--origin-properties", action="store_true",
                    help="the dint_diff mutant against the origin properties alone")
    ap.add_argument("--mutmut", nargs="+", metavar="NAME",
                    help="mutants of the last mutation run instead of the issue's list")
    ap.add_argument("--tests", nargs="+", metavar="PATH",
                    help="run these tests instead of all the fast tests of plc/")
    args = ap.parse_args(argv)
    if args.mutmut:
        survived = 0
        for name in args.mutmut:
            r = run_mutmut(name, args.tests or FAST_TESTS)
            survived += not r["killed"]
            print(json.dumps(r, ensure_ascii=False) if args.json else
                  f"{'KILLED  ' if r['killed'] else 'SURVIVED'} {name}: {r['failed'] or '-'}",
                  flush=True)
        return 1 if survived else 0
    rows = MUTANTS if not args.origin_properties else MUTANTS[-1:]
    tests = ORIGIN_PROPERTIES if args.origin_properties else FAST_TESTS
    survived = 0
    for what, path, old, new in rows:
        r = run_one(what, path, old, new, tests, first_only=not args.origin_properties)
        survived += not r["killed"]
        if args.json:
            print(json.dumps(r), flush=True)
        else:
            print(f"{'KILLED  ' if r['killed'] else 'SURVIVED'} {what}: {r['failed'] or '-'}",
                  flush=True)
    return 1 if survived else 0


if __name__ == "__main__":
    raise SystemExit(main())
