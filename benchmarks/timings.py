"""Time the README's two commands and write what they printed and how long they took.

    python -m iknap_bench.timings --markdown docs/timings.md            # both commands
    python -m iknap_bench.timings --markdown docs/timings.md quick      # one of them

Run it in a fresh clone (``git clone``, then this command with the clone's system Python:
the commands create ``.venv/`` themselves) to time what a new user meets; the README shows the
file between its generated-block markers. Each command runs once, in the repository, with its
output captured; the file keeps the last lines it printed, its wall time, the machine's cores
and load, and the version it ran.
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


def markdown(results: dict[str, tuple[float, int, list[str]]], root: Path = ROOT) -> str:
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    from iknap_env import __version__

    out = [f"Measured with iknap-env {__version__} on {os.cpu_count()} cores "
           f"({platform.system()}, Python {platform.python_version()}), load {load:.1f} at the "
           "end; each command run once, in this order.", "",
           "| command | wall time | exit status | last lines printed |", "|---|---|---|---|"]
    for name, (wall, rc, tail) in results.items():
        shown = "<br>".join(f"`{ln.strip()}`" for ln in tail) or "–"
        out.append(f"| `{COMMANDS[name]}` | {_minutes(wall)} | {rc} | {shown} |")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m iknap_bench.timings", description=__doc__,
                                 formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("commands", nargs="*", default=[], metavar="NAME",
                    help=f"which of {list(COMMANDS)} (default: all)")
    ap.add_argument("--markdown", type=Path, default=None, help="write the table here")
    args = ap.parse_args(argv)
    unknown = sorted(set(args.commands) - set(COMMANDS))
    if unknown:
        ap.error(f"unknown commands {unknown}; allowed: {list(COMMANDS)}")
    results = {}
    for name in args.commands or COMMANDS:
        print(f"timing {COMMANDS[name]} ...", flush=True)
        results[name] = time_command(COMMANDS[name])
        print(f"  {_minutes(results[name][0])}, exit status {results[name][1]}", flush=True)
    text = markdown(results)
    if args.markdown:
        args.markdown.write_text(text)
    print(text)
    return max(rc for _, rc, _ in results.values())


if __name__ == "__main__":
    sys.exit(main())
