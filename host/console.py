"""Progress bars (stderr) and result tables (stdout) with rich, kept out of the way of --json;
the one JSON object a command prints, and the clear refusal of a bad option."""

from __future__ import annotations

import json
import sys
from contextlib import contextmanager
from typing import Callable, Iterator

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

err_console = Console(file=sys.stderr, highlight=False)
# a table piped to a file or another program keeps its columns (rich would fold it to 80)
out_console = Console(file=sys.stdout, highlight=False,
                      width=None if sys.stdout.isatty() else 132)


def emit_json(obj) -> None:
    """``--json``: the command's one JSON object, a line on stdout, flushed."""
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def refusing(run: Callable, args, errors: tuple = (ValueError,)) -> int:
    """``run(args)``, with a bad option or parameter (``errors``) said on stderr as
    ``fieldplc experiment NAME: error: ...`` and exit code 2 instead of a traceback."""
    try:
        return run(args)
    except errors as exc:
        print(f"fieldplc experiment {args.name}: error: {exc}", file=sys.stderr)
        return 2


@contextmanager
def progress(total: int, description: str, enabled: bool = True
             ) -> Iterator[Callable[..., None]]:
    """A progress bar on stderr; yields ``advance(info=None)``, which moves it by one and, when
    ``info`` is given, shows that text (live counts) beside it."""
    if not enabled or total <= 0:
        yield lambda info=None: None
        return
    if not err_console.is_terminal:
        # stderr to a file or a pipe (a long sweep in the background): a plain line at every
        # twentieth of the way, not a bar that only shows when it is done
        import time
        t0 = time.monotonic()
        state = {"done": 0}

        def advance_plain(info: str | None = None) -> None:
            before = state["done"] * 20 // total
            state["done"] += 1
            if state["done"] * 20 // total > before or state["done"] == total:
                s = int(time.monotonic() - t0)
                print(f"{description}: {state['done']}/{total} "
                      f"({100 * state['done'] // total} %), {s // 60}:{s % 60:02d} elapsed"
                      + (f", {info}" if info else ""), file=sys.stderr, flush=True)
        yield advance_plain
        return
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), TextColumn("{task.fields[info]}"), console=err_console,
                  transient=False) as p:
        task = p.add_task(description, total=total, info="")

        def advance(info: str | None = None) -> None:
            if info is None:
                p.advance(task)
            else:
                p.update(task, advance=1, info=info)
        yield advance


def table(title: str, columns: list[str], rows: list[list], caption: str | None = None) -> None:
    t = Table(title=title, caption=caption)
    for c in columns:
        t.add_column(c, justify="right" if c != columns[0] else "left")
    for r in rows:
        t.add_row(*[str(x) for x in r])
    out_console.print(t)
