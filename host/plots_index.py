"""The experiments' last figures, for the web monitor's page (``serve --http``): every command
that writes figures (``--plots DIR``) records their paths under its name in one JSON file,
``out/plots-index.json`` below the working directory unless ``FIELDPLC_PLOTS_INDEX`` names
another. The page lists and serves only the files named there."""

from __future__ import annotations

import json
import os
import time

__all__ = ["index_path", "record", "figures", "PLOT_ERRORS"]

#: figures a command could not write (a full disk): the command prints its results all the same,
#: then the CLI says these and exits 1 (host.cli.main)
PLOT_ERRORS: list[str] = []


def index_path() -> str:
    return os.environ.get("FIELDPLC_PLOTS_INDEX") or os.path.join("out", "plots-index.json")


def record(name: str, paths: list[str]) -> None:
    """Record ``paths`` (made absolute) as experiment ``name``'s last figures. A broken or
    unwritable index is replaced or skipped: figures are never lost for it."""
    if not paths:
        return
    path = index_path()
    try:
        with open(path, encoding="utf-8") as f:
            index = json.load(f)
        if not isinstance(index, dict):
            index = {}
    except (OSError, ValueError):
        index = {}
    index[name] = {"when": time.strftime("%Y-%m-%d %H:%M:%S"),
                   "paths": [os.path.abspath(p) for p in paths]}
    try:
        os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
        tmp = path + ".tmp"
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(index, f, indent=1)
        os.replace(tmp, path)
    except OSError:
        pass


def figures(name: str | None, res: dict, make, key: str = "plots") -> list[str]:
    """``res[key] = make()`` (the paths of the figures it wrote) and the figures recorded as
    ``name``'s (None: the caller records them). A figure that cannot be written (a full disk,
    a folder removed meanwhile) is not the end of the results it draws: ``res[key]`` is then
    empty, ``res["plots_error"]`` says why, and so does :data:`PLOT_ERRORS`, which the command
    line says after the results."""
    try:
        paths = list(make())
    except OSError as exc:
        why = f"{exc.filename}: " if exc.filename else ""
        msg = f"figures not written: {why}{exc.strerror or exc}"
        res[key] = []
        res["plots_error"] = msg
        PLOT_ERRORS.append(msg)
        return []
    res[key] = paths
    if name:
        record(name, paths)
    return paths
