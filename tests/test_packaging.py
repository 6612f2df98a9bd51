"""What an installed fieldplc needs besides its Python: every data file under plc/, host/ and
sim/ (the CAN database, the committed ST the ST engine runs, the web monitor's page) is declared
as package data in pyproject.toml, so that a wheel carries it, not only a checkout."""

import fnmatch
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_data_file_is_package_data():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    package_data = cfg["tool"]["setuptools"]["package-data"]
    missing = []
    for top in ("plc", "host", "sim"):
        for f in sorted((ROOT / top).rglob("*")):
            if not f.is_file() or f.suffix in (".py", ".pyc") or "__pycache__" in f.parts:
                continue
            rel = f.relative_to(ROOT)
            ok = False
            for pkg, globs in package_data.items():
                base = Path(*pkg.split("."))
                try:
                    inner = rel.relative_to(base)
                except ValueError:
                    continue
                if any(fnmatch.fnmatch(inner.as_posix(), g) for g in globs):
                    ok = True
            if not ok:
                missing.append(rel.as_posix())
    assert missing == [], f"not declared as package data in pyproject.toml: {missing}"
