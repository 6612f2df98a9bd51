"""Hypothesis profiles: ``default`` for `make test`; ``mutation`` for `make mutation`, where a
failing example only has to be found, not shrunk (shrinking a killed mutant's counterexample
costs minutes and decides nothing), and every run draws the same examples so that the score
repeats; ``soak`` for hunting bugs (`make soak`): a property without a budget of its own draws
1000 examples (100 by default), a heavy one ten times its budget (tests/budget.py). Choose one
with HYPOTHESIS_PROFILE."""

import os

from hypothesis import Phase, settings

settings.register_profile("mutation", phases=[Phase.explicit, Phase.generate], database=None,
                          derandomize=True, deadline=None)
settings.register_profile("soak", max_examples=1000, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))


def pytest_collection_modifyitems(session, config, items):
    """Under `make mutation`, run a mutant's tests fastest first: the run stops at the first
    failure (-x), so a mutant is then caught by the cheapest test that catches it. mutmut hands
    pytest its tests as a set (an order that changes from run to run); the durations are those
    of mutmut's own clean run (mutants/mutmut-stats.json, the working folder of the run)."""
    from tests.budget import MUTATION

    if not MUTATION:
        _longest_files_first(items)
        return
    import json
    from pathlib import Path

    stats = Path("mutmut-stats.json")
    if not stats.is_file():
        return
    try:
        duration = json.loads(stats.read_text()).get("duration_by_test", {})
    except ValueError:
        return
    items.sort(key=lambda item: (duration.get(item.nodeid, float("inf")), item.nodeid))


# The test files that take longest (seconds on one worker of `make test`, measured), in that
# order: `make test` hands whole files to its two workers in collection order (--dist
# loadfile), and a long file dealt out last leaves the other worker idle while it runs. Longest
# first, the rest after them in their own order, balances the two (a file missing from the list
# only runs later, never not at all).
LONGEST_FILES = ("test_boom_experiments.py", "test_runtime_memory.py", "test_seed_sweep.py",
                 "test_st_export.py",
                 "test_boom_seeds.py", "test_soybean_experiments.py", "test_cli_paths.py",
                 "test_explain.py", "test_vision_cli.py", "test_spray.py", "test_modbus.py")


def _longest_files_first(items) -> None:
    rank = {name: k for k, name in enumerate(LONGEST_FILES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))   # stable: a file's order


# the experiments' figures index (host.plots_index): a test's figures never land in the
# working folder's out/plots-index.json
import atexit as _atexit  # noqa: E402
import shutil as _shutil  # noqa: E402
import tempfile as _tempfile  # noqa: E402

if "FIELDPLC_PLOTS_INDEX" not in os.environ:
    # made by the first pytest process (its workers inherit it) and removed when it ends
    _plots_dir = _tempfile.mkdtemp(prefix="fieldplc-plots-")
    os.environ["FIELDPLC_PLOTS_INDEX"] = os.path.join(_plots_dir, "index.json")
    _atexit.register(_shutil.rmtree, _plots_dir, True)
# every `serve` of a test starts cold unless the test names its own --retain file (one test's
# parameter writes must not reach the next through out/retain-*.json)
os.environ.setdefault("FIELDPLC_RETAIN", "off")
