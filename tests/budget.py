"""Example budgets of the heavy properties (those that run whole bench passes or long traces).

`make test` runs each with its full budget, `make soak` (HYPOTHESIS_PROFILE=soak) ten times
it. `make mutation` (HYPOTHESIS_PROFILE=mutation) runs a quarter of it: a mutant that survives runs every test that calls its function, and these
few properties were most of that cost; the decision tables and the boundary tests pin the same
behaviour at a fraction of it (docs/testing.md)."""

import os

MUTATION = os.environ.get("HYPOTHESIS_PROFILE") == "mutation"
SOAK = os.environ.get("HYPOTHESIS_PROFILE") == "soak"


def examples(n: int) -> int:
    """``n`` examples, a quarter of them (at least 5) under the mutation profile, ten times as
    many under the soak profile."""
    if MUTATION:
        return max(5, n // 4)
    return 10 * n if SOAK else n
