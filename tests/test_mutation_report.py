"""The mutation report's bookkeeping (tests/mutation_report.py): a survivor is equivalent when
docs/testing.md lists its change in its function, whatever number mutmut gave it."""

import json

from tests import mutation_report as M

ORIG = '''
class C:
    def xǁCǁf__mutmut_orig(self, a):
        """A doc."""
        if a > 0:
            return a | 1
        return 2
'''


def _mutant(n: int, old: str, new: str) -> str:
    body = ORIG.split("class C:\n", 1)[1].replace("__mutmut_orig", f"__mutmut_{n}")
    return body.replace(old, new)


def _tree(tmp_path, mutants: list[str], codes: dict[str, int]):
    d = tmp_path / "mutants" / "plc"
    d.mkdir(parents=True)
    (d / "m.py").write_text(ORIG + "".join(mutants))
    (d / "m.py.meta").write_text(json.dumps({"exit_code_by_key": codes}))
    return tmp_path / "mutants"


def test_a_listed_change_is_equivalent_under_any_number(tmp_path):
    mutants = [_mutant(1, "a > 0", "a >= 0"), _mutant(7, "a | 1", "a & 1"),
               _mutant(9, "return 2", "return 3")]
    codes = {"plc.m.xǁCǁf__mutmut_1": 0, "plc.m.xǁCǁf__mutmut_7": 0,
             "plc.m.xǁCǁf__mutmut_9": 1}
    root = _tree(tmp_path, mutants, codes)
    change = M.changes(list(codes), root)
    assert change["plc.m.xǁCǁf__mutmut_1"] == "-if a > 0: / +if a >= 0:"
    assert change["plc.m.xǁCǁf__mutmut_7"] == "-return a | 1 / +return a & 1"
    doc = tmp_path / "testing.md"
    # listed under another number (the function gained a line above it), and a pipe escaped
    doc.write_text("| `plc.m.xǁCǁf__mutmut_3` | `-if a > 0: / +if a >= 0:` | a is never 0 |\n"
                   "| `plc.m.xǁCǁf__mutmut_7` | `-return a \\| 1 / +return a & 1` | odd |\n")
    equiv = M.equivalents(doc)
    r = M.report(M.collect(root), equiv, change)
    m = r["modules"]["plc.m"]
    assert m["equivalent"] == ["plc.m.xǁCǁf__mutmut_1", "plc.m.xǁCǁf__mutmut_7"]
    assert m["unexplained"] == [] and m["killed"] == 1


def test_a_listed_number_with_another_change_is_not_equivalent(tmp_path):
    codes = {"plc.m.xǁCǁf__mutmut_1": 0}
    root = _tree(tmp_path, [_mutant(1, "return 2", "return None")], codes)
    doc = tmp_path / "testing.md"
    doc.write_text("| `plc.m.xǁCǁf__mutmut_1` | `-if a > 0: / +if a >= 0:` | a is never 0 |\n")
    r = M.report(M.collect(root), M.equivalents(doc), M.changes(list(codes), root))
    assert r["modules"]["plc.m"]["unexplained"] == ["plc.m.xǁCǁf__mutmut_1"]
