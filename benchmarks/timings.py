"""Time the README's two commands and write what they printed and how long they took.

    python -m iknap_bench.timings --root CLONE --markdown docs/timings/commands.md         # both
    python -m iknap_bench.timings quick --root CLONE --markdown docs/timings/commands.md   # one

``CLONE`` is a fresh ``git clone`` of the repository: the commands create its ``.venv/``
themselves, so this times what a new user meets (the clone is left set up). The README shows
the file between its generated-block markers. Each command runs once, with its output
captured; a row keeps the last lines it printed, its wall time, exit status, the machine's
cores and load; rows of commands not run this time are kept from the file.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["COMMANDS", "main"]

ROOT = Path(__file__).resolve().parent.parent
#: name -> the README's command line (the README shows these exact lines)
COMMANDS: dict[str, str] = {
    "quick": "bash scripts/quick.sh",
    "test": "bash scripts/test.sh",
}
TAIL_LINES = 3


def _minutes(seconds: float) -> str:
    m, s = divmod(round(seconds), 60)
    return f"{m} min {s:02d} s" if m else f"{s} s"


def time_command(command: str, root: Path = ROOT) -> tuple[float, int, list[str]]:
    """(wall seconds, exit status, last lines printed) of one run of ``command``."""
    t0 = time.perf_counter()
    proc = subprocess.run(command, shell=True, cwd=root, text=True, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT)
    wall = time.perf_counter() - t0
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    return wall, proc.returncode, lines[-TAIL_LINES:]


HEADER = ["| command | wall time | exit status | last lines printed | machine |",
          "|---|---|---|---|---|"]


def row(name: str, wall: float, rc: int, tail: list[str]) -> str:
    from iknap_env import __version__

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    shown = "<br>".join(f"`{ln.strip().replace('|', '/')}`" for ln in tail) or "–"
    machine = (f"{os.cpu_count()} cores, load {load:.1f} at the end, {platform.system()}, "
               f"Python {platform.python_version()}, iknap-env {__version__}")
    return f"| `{COMMANDS[name]}` | {_minutes(wall)} | {rc} | {shown} | {machine} |"


def markdown(rows: dict[str, str]) -> str:
    """The table, one row per command in ``COMMANDS`` order."""
    body = [rows[name] for name in COMMANDS if name in rows]
    return ("Each command run once in a fresh clone (`python -m iknap_bench.timings`).\n\n"
            + "\n".join(HEADER + body) + "\n")


def _old_rows(path: Path | None) -> dict[str, str]:
    if path is None or not path.is_file():
        return {}
    out = {}
    for line in path.read_text().splitlines():
        for name, command in COMMANDS.items():
            if line.startswith(f"| `{command}` |"):
                out[name] = line
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m iknap_bench.timings", description=__doc__,
                                 formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("commands", nargs="*", default=[], metavar="NAME",
                    help=f"which of {list(COMMANDS)} (default: all)")
    ap.add_argument("--markdown", type=Path, default=None, help="write the table here")
    ap.add_argument("--root", type=Path, default=ROOT,
                    help="the repository to run the commands in (default: this one)")
    args = ap.parse_args(argv)
    unknown = sorted(set(args.commands) - set(COMMANDS))
    if unknown:
        ap.error(f"unknown commands {unknown}; allowed: {list(COMMANDS)}")
    rows = _old_rows(args.markdown)
    worst = 0
    for name in args.commands or COMMANDS:
        print(f"timing {COMMANDS[name]} in {args.root} ...", flush=True)
        wall, rc, tail = time_command(COMMANDS[name], args.root)
        print(f"  {_minutes(wall)}, exit status {rc}", flush=True)
        rows[name] = row(name, wall, rc, tail)
        worst = max(worst, rc)
    text = markdown(rows)
    if args.markdown:
        args.markdown.write_text(text)
    print(text)
    return worst


if __name__ == "__main__":
    sys.exit(main())
