"""``fieldplc export-st``: the ST of every POU of plc/ (committed in plc/st/), and where it goes."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

#: where the committed export lives
ST_DIR = Path(__file__).resolve().parents[2] / "plc" / "st"


class ExportError(Exception):
    """A bad --out (not a directory, not writable) or a construct the translator refuses."""


def write_export(out: Path) -> dict[str, str]:
    """Write every exported file into ``out`` (created if missing); returns {name: text}."""
    from host.st.translate import STError, export

    try:
        files = export()
    except STError as e:
        raise ExportError(f"cannot translate: {e}") from None
    if out.exists() and not out.is_dir():
        raise ExportError(f"--out {out} exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
        for name, text in files.items():
            (out / name).write_text(text, encoding="utf-8")
    except OSError as e:
        raise ExportError(f"cannot write to --out {out}: {e.strerror or e}") from None
    return files


def write_plcopen(path: Path) -> None:
    from host.st.plcopen import write
    if path.is_dir():
        raise ExportError(f"--plcopen {path} is a directory")
    try:
        write(str(path))
    except OSError as e:
        raise ExportError(f"cannot write --plcopen {path}: {e.strerror or e}") from None


def add_parser(sub) -> None:
    s = sub.add_parser("export-st", help="write the IEC 61131-3 structured text of every POU "
                                         "(the port to a real PLC)")
    s.add_argument("--out", metavar="DIR", default=None,
                   help=f"folder for the .st files (default: plc/st of this checkout)")
    s.add_argument("--plcopen", metavar="FILE.xml", default=None,
                   help="also write every POU and data type as one PLCopen TC6 XML (v2.01) "
                        "project, for OpenPLC Editor, Beremiz and CODESYS")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=run)


def run(args) -> int:
    out = Path(args.out) if args.out else ST_DIR
    try:
        files = write_export(out)
        if args.plcopen:
            write_plcopen(Path(args.plcopen))
    except ExportError as e:
        print(f"fieldplc export-st: error: {e}", file=sys.stderr)
        return 2
    pous = {name: [ln.split()[1] for ln in text.splitlines()
                   if ln.startswith(("FUNCTION_BLOCK ", "FUNCTION ", "PROGRAM "))]
            for name, text in files.items()}
    if args.json:
        sys.stdout.write(json.dumps({"out": os.fspath(out), "files": pous,
                                     "plcopen": args.plcopen}) + "\n")
    else:
        for name, names in pous.items():
            print(f"{out / name}: {', '.join(names)}")
        if args.plcopen:
            print(f"{args.plcopen}: PLCopen TC6 XML project")
    return 0
