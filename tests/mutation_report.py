"""The mutation score of plc/ per module, from the results `mutmut run` leaves in mutants/.

    python -m tests.mutation_report [--json] [--survivors]

A mutant is caught when a test failed on it (killed) or it made the tests hang past mutmut's
time limit (timeout); it is missed when every test passed (survived) or no selected test ran
the function (no tests). The survivors that docs/testing.md lists as equivalent (a change no
behaviour can tell apart) are reported as such; any other survivor is named.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

CAUGHT = {1: "killed", 3: "killed", 36: "timeout", -24: "timeout", 24: "timeout",
          152: "timeout", 255: "timeout"}
MISSED = {0: "survived", 5: "no tests", 33: "no tests"}
TARGET = 0.90


def equivalents(doc: Path = Path("docs/testing.md")) -> dict[str, str]:
    """Mutant name -> reason, from the table rows ``| `plc.x.y__mutmut_N` | reason |``."""
    out: dict[str, str] = {}
    if doc.exists():
        for m in re.finditer(r"^\| `(plc\.[\w.ǁ]+__mutmut_\d+)` \| (.+?) \|$", doc.read_text(),
                             re.M):
            out[m.group(1)] = m.group(2)
    return out


def collect(mutants_dir: Path = Path("mutants")) -> dict[str, dict[str, str]]:
    """Module -> {mutant name: status}."""
    out: dict[str, dict[str, str]] = {}
    for meta in sorted((mutants_dir / "plc").glob("*.py.meta")):
        data = json.loads(meta.read_text())
        module = "plc." + meta.name[:-len(".py.meta")]
        rows = {}
        for name, code in data["exit_code_by_key"].items():
            rows[name] = CAUGHT.get(code) or MISSED.get(code) or (
                "not checked" if code is None else f"exit {code}")
        if rows:
            out[module] = rows
    return out


def report(results: dict[str, dict[str, str]], equiv: dict[str, str]) -> dict:
    modules = {}
    for module, rows in results.items():
        caught = sum(1 for s in rows.values() if s in ("killed", "timeout"))
        total = len(rows)
        checked = sum(1 for s in rows.values() if s != "not checked")
        missed = sorted(n for n, s in rows.items() if s in ("survived", "no tests"))
        modules[module] = {
            "mutants": total, "killed": sum(1 for s in rows.values() if s == "killed"),
            "timeout": sum(1 for s in rows.values() if s == "timeout"),
            "survived": sum(1 for s in rows.values() if s == "survived"),
            "no_tests": sum(1 for s in rows.values() if s == "no tests"),
            "not_checked": sum(1 for s in rows.values() if s == "not checked"),
            "score": round(caught / checked, 4) if checked else None,
            "complete": checked == total,
            "equivalent": [n for n in missed if n in equiv],
            "unexplained": [n for n in missed if n not in equiv],
        }
    total = sum(m["mutants"] for m in modules.values())
    checked = sum(m["mutants"] - m["not_checked"] for m in modules.values())
    caught = sum(m["killed"] + m["timeout"] for m in modules.values())
    return {"modules": modules, "mutants": total, "checked": checked,
            "score": round(caught / checked, 4) if checked else None,
            "complete": checked == total,
            "below_target": [k for k, m in modules.items()
                             if m["score"] is not None and m["score"] < TARGET],
            "unexplained": sum(len(m["unexplained"]) for m in modules.values())}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.mutation_report", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ap.add_argument("--survivors", action="store_true",
                    help="name every survivor not listed as equivalent")
    args = ap.parse_args(argv)
    results = collect()
    if not results:
        print("no mutation results in mutants/: run `make mutation` first", file=sys.stderr)
        return 2
    r = report(results, equivalents())
    if args.json:
        print(json.dumps(r))
        return 0
    def pct(v):
        return "     -" if v is None else f"{100 * v:>6.1f}%"

    print(f"{'module':<22} {'mutants':>7} {'killed':>6} {'timeout':>7} {'survived':>8} "
          f"{'no tests':>8} {'unrun':>6} {'equiv.':>6} {'score':>7}")
    for module, m in r["modules"].items():
        print(f"{module:<22} {m['mutants']:>7} {m['killed']:>6} {m['timeout']:>7} "
              f"{m['survived']:>8} {m['no_tests']:>8} {m['not_checked']:>6} "
              f"{len(m['equivalent']):>6} {pct(m['score'])}")
    print(f"{'plc/':<22} {r['mutants']:>7} {'':>6} {'':>7} {'':>8} {'':>8} "
          f"{r['mutants'] - r['checked']:>6} {'':>6} {pct(r['score'])}")
    sys.stdout.flush()
    if not r["complete"]:
        print("the run did not finish: the scores are over the mutants it checked",
              file=sys.stderr)
    if args.survivors:
        for module, m in r["modules"].items():
            for name in m["unexplained"]:
                print(f"survived: {name}")
    if r["below_target"]:
        print(f"below {TARGET:.0%}: {', '.join(r['below_target'])}", file=sys.stderr)
    if r["unexplained"]:
        print(f"{r['unexplained']} survivors neither killed nor listed as equivalent in "
              f"docs/testing.md (--survivors names them)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
