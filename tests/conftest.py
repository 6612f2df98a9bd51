"""Hypothesis profiles: ``default`` for `make test`; ``mutation`` for `make mutation`, where a
failing example only has to be found, not shrunk (shrinking a killed mutant's counterexample
costs minutes and decides nothing), and every run draws the same examples so that the score
repeats. Choose one with HYPOTHESIS_PROFILE."""

import os

from hypothesis import Phase, settings

settings.register_profile("mutation", phases=[Phase.explicit, Phase.generate], database=None,
                          derandomize=True, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))
