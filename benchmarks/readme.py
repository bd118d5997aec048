"""Keep the README's result tables equal to the files the benchmark scripts wrote.

A block in README.md between

    <!-- BEGIN generated: docs/gate.md -->
    ...
    <!-- END generated: docs/gate.md -->

is the file ``docs/gate.md`` (a script's own output, e.g. ``python -m iknap_bench.gate
--markdown docs/gate.md``); ``docs/paper/report.md#capability`` takes only the section of
that file under the heading ``## capability`` (up to the next heading of the same level).
Nothing in such a block is typed by hand::

    python -m iknap_bench.readme          # rewrite the blocks from the files
    python -m iknap_bench.readme --check  # exit 1 if a block differs (tests/test_readme.py)
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

__all__ = ["render", "main"]

ROOT = Path(__file__).resolve().parent.parent
BLOCK = re.compile(r"(<!-- BEGIN generated: (?P<src>[^\n]+?) -->\n)(?P<body>.*?)"
                   r"(<!-- END generated: (?P=src) -->)", re.S)


def _section(text: str, heading: str) -> str:
    lines = text.splitlines()
    for i, line in enumerate(lines):
        m = re.match(r"(#+) (.*)", line)
        if m and m.group(2).strip() == heading:
            level = len(m.group(1))
            out = []
            for nxt in lines[i + 1:]:
                m2 = re.match(r"(#+) ", nxt)
                if m2 and len(m2.group(1)) <= level:
                    break
                out.append(nxt)
            return "\n".join(out).strip("\n")
    raise ValueError(f"no heading {heading!r} in the source file")


def source_text(src: str, root: Path = ROOT) -> str:
    """The text a block stands for: a file, or the section ``file#heading`` of it."""
    path, _, heading = src.partition("#")
    file = root / path
    if not file.is_file():
        raise ValueError(f"generated block names {path!r}, which does not exist; run the "
                         "script that writes it first")
    text = file.read_text()
    return (_section(text, heading) if heading else text).strip("\n")


def render(readme: str, root: Path = ROOT) -> str:
    """README text with every generated block replaced by its source."""
    def fill(m: re.Match[str]) -> str:
        return m.group(1) + source_text(m.group("src"), root) + "\n" + m.group(4)

    return BLOCK.sub(fill, readme)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--check", action="store_true", help="only check; exit 1 on a difference")
    ap.add_argument("--readme", type=Path, default=ROOT / "README.md")
    args = ap.parse_args(argv)
    text = args.readme.read_text()
    new = render(text, args.readme.parent)
    if args.check:
        if new != text:
            print(f"{args.readme}: generated blocks differ from their sources; run "
                  "python -m iknap_bench.readme", file=sys.stderr)
            return 1
        return 0
    args.readme.write_text(new)
    print(f"{args.readme}: {len(BLOCK.findall(text))} generated blocks written")
    return 0


if __name__ == "__main__":
    sys.exit(main())
