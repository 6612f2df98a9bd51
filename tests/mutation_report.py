"""The mutation score of plc/ per module, from the results `mutmut run` leaves in mutants/.

    python -m tests.mutation_report [--json] [--survivors]

A mutant is caught when a test failed on it (killed) or it made the tests hang past mutmut's
time limit (timeout); it is missed when every test passed (survived) or no selected test ran
the function (no tests). The survivors that docs/testing.md lists as equivalent (a change no
behaviour can tell apart) are reported as such; any other survivor is named.

mutmut numbers a function's mutants in the order it makes them, so a line added to a function
renumbers every mutant after it. The table therefore gives each equivalent's change as well
(the lines it takes out and puts in, ``-old`` / ``+new``), read from mutants/: a survivor is
equivalent when the table lists the same change in the same function, whatever its number now
(two mutants making one change to two identical lines of a function share that row: the
reason must hold for both).
``--table`` prints a row for every survivor, its reason taken from the table where the change
is listed, so that the table can be written again after a run.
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


ROW = re.compile(r"^\| `(plc\.[\w.ǁ]+__mutmut_\d+)` \| `(.*?)` \| (.+?) \|$", re.M)


def function_of(name: str) -> str:
    """``plc.soybean.xǁCǁf__mutmut_12`` -> ``plc.soybean.xǁCǁf``."""
    return name.rsplit("__mutmut_", 1)[0]


def equivalents(doc: Path = Path("docs/testing.md")) -> dict[tuple[str, str], str]:
    """(function, change) -> reason, from the table rows ``| `name` | `change` | reason |``
    (a ``|`` inside the change is written ``\\|``)."""
    out: dict[tuple[str, str], str] = {}
    if doc.exists():
        for m in ROW.finditer(doc.read_text()):
            out[(function_of(m.group(1)), m.group(2).replace("\\|", "|"))] = m.group(3)
    return out


def _functions(source: str) -> dict[str, str]:
    """Every mutmut function of a mutated module (``…__mutmut_orig``, ``…__mutmut_N``) by its
    name: its source from the ``def`` on, the name itself taken out of it."""
    import ast
    out: dict[str, str] = {}
    lines = source.splitlines()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and "__mutmut_" in node.name:
            text = "\n".join(lines[node.lineno - 1:node.end_lineno])
            out[node.name] = text.replace(node.name, "F", 1)
    return out


def changes(names: list[str], mutants_dir: Path = Path("mutants")) -> dict[str, str]:
    """Mutant name -> its change against the original (``-old / +new``, each side's lines
    stripped and joined by `` ; ``), read from the mutated sources in ``mutants_dir``."""
    import difflib
    out: dict[str, str] = {}
    by_module: dict[str, list[str]] = {}
    for n in names:
        module, _, _ = n.rpartition(".x")
        by_module.setdefault(module, []).append(n)
    for module, ns in by_module.items():
        path = mutants_dir / (module.replace(".", "/") + ".py")
        if not path.exists():
            continue
        funcs = _functions(path.read_text())
        for n in ns:
            local = n[len(module) + 1:]
            orig = funcs.get(function_of(local) + "__mutmut_orig")
            mutant = funcs.get(local)
            if orig is None or mutant is None:
                continue
            minus, plus = [], []
            for line in difflib.ndiff(orig.splitlines(), mutant.splitlines()):
                if line.startswith("- "):
                    minus.append(line[2:].strip())
                elif line.startswith("+ "):
                    plus.append(line[2:].strip())
            out[n] = f"-{' ; '.join(minus)} / +{' ; '.join(plus)}"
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


def report(results: dict[str, dict[str, str]], equiv: dict[tuple[str, str], str],
           change: dict[str, str] | None = None) -> dict:
    """Scores per module; ``change`` (mutant -> change, ``changes``) tells the survivors that
    ``equiv`` lists from the rest."""
    change = {} if change is None else change

    def listed(n: str) -> bool:
        return (function_of(n), change.get(n)) in equiv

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
            "equivalent": [n for n in missed if listed(n)],
            "unexplained": [n for n in missed if not listed(n)],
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
                    help="name every survivor not listed as equivalent, with its change")
    ap.add_argument("--table", action="store_true",
                    help="print the equivalents table's rows for every survivor (the reason "
                         "from the table where its change is listed, else TODO)")
    args = ap.parse_args(argv)
    results = collect()
    if not results:
        print("no mutation results in mutants/: run `make mutation` first", file=sys.stderr)
        return 2
    missed = [n for rows in results.values() for n, st in rows.items()
              if st in ("survived", "no tests")]
    change = changes(missed)
    equiv = equivalents()
    if args.table:
        for n in sorted(missed):
            c = change.get(n, "?")
            why = equiv.get((function_of(n), c), "TODO")
            print(f"| `{n}` | `{c.replace('|', chr(92) + '|')}` | {why} |")
        return 0
    r = report(results, equiv, change)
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
                print(f"survived: {name}  {change.get(name, '')}")
    if r["below_target"]:
        print(f"below {TARGET:.0%}: {', '.join(r['below_target'])}", file=sys.stderr)
    if r["unexplained"]:
        print(f"{r['unexplained']} survivors neither killed nor listed as equivalent in "
              f"docs/testing.md (--survivors names them)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
