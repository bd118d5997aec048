"""Keep the result tables of the README and the docs pages equal to the files the scripts wrote.

A block in README.md or a docs page (``PAGES``) between

    <!-- BEGIN generated: docs/gate.md -->
    ...
    <!-- END generated: docs/gate.md -->

is the file ``docs/gate.md`` (a script's own output, e.g. ``python -m iknap_bench.gate
--markdown docs/gate.md``); ``docs/paper/report.md#capability`` takes only the section of
that file under the heading ``## capability`` (up to the next heading of the same level).
Nothing in such a block is typed by hand::

    python -m iknap_bench.readme          # rewrite the blocks of every page from the files
    python -m iknap_bench.readme --check  # exit 1 if a block differs (tests/test_readme.py)

Outside the blocks a page may quote a figure "mean ± half-width" from a result; ``--check``
also fails when such a figure matches no "x ± y" of any committed result file under docs/
(rounded to the digits the page shows), so a quoted number cannot outlive its source.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

__all__ = ["PAGES", "render", "stale_figures", "main"]

ROOT = Path(__file__).resolve().parent.parent
#: The hand-written pages (repo-relative): the README and the docs site's pages. Everything else
#: under docs/ is a script's output.
PAGES: tuple[str, ...] = (
    "README.md", "docs/index.md", "docs/install.md", "docs/environment.md", "docs/torchrl.md",
    "docs/benchmarl.md", "docs/scenarios.md", "docs/selectors.md", "docs/benchmark.md",
    "docs/extending.md",
    "docs/reproducing.md", "docs/learned.md", "docs/performance.md", "docs/limitations.md",
    "docs/design.md", "docs/testing.md", "docs/api.md",
)
#: "12.3 ± 4.5" (a sign, a unit or % may stand between the two numbers)
FIGURE = re.compile(r"([-+−]?\d[\d,]*(?:\.\d+)?)\s*(?:%|s|m)?\s*±\s*(\d[\d,]*(?:\.\d+)?)")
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


def _number(text: str) -> float:
    return float(text.replace(",", "").replace("−", "-"))


def _figures(text: str) -> list[tuple[str, str]]:
    return [(m.group(1), m.group(2)) for m in FIGURE.finditer(text)]


def _matches(shown: tuple[str, str], source: tuple[float, float]) -> bool:
    """``shown`` (as printed, e.g. "+3.8", "1.2") is ``source`` rounded to the shown digits; the
    sign is free (prose says "2.0 ± 2.9 s ahead" of a difference of -1.97 ± 2.86)."""
    for text, value in zip(shown, source, strict=True):
        digits = len(text.partition(".")[2])
        if abs(abs(_number(text)) - abs(value)) > 0.5 * 10.0 ** -digits + 1e-9:
            return False
    return True


def result_figures(root: Path = ROOT) -> set[tuple[float, float]]:
    """Every "x ± y" of the committed result files: the markdown under docs/ that no page is."""
    pages = {root / p for p in PAGES}
    out: set[tuple[float, float]] = set()
    for f in sorted((root / "docs").rglob("*.md")):
        if f not in pages:
            out.update((_number(a), _number(b)) for a, b in _figures(f.read_text()))
    return out


def stale_figures(page: str, root: Path = ROOT,
                  sources: set[tuple[float, float]] | None = None) -> list[str]:
    """The "x ± y" figures of ``page`` outside its generated blocks that no result file holds."""
    sources = result_figures(root) if sources is None else sources
    text = BLOCK.sub("", (root / page).read_text())
    return [f"{a} ± {b}" for a, b in _figures(text)
            if not any(_matches((a, b), s) for s in sources)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--check", action="store_true", help="only check; exit 1 on a difference")
    ap.add_argument("--root", type=Path, default=ROOT, help="the repository (default: this one)")
    args = ap.parse_args(argv)
    bad = 0
    sources = result_figures(args.root)
    for page in PAGES:
        path = args.root / page
        text = path.read_text()
        new = render(text, args.root)
        if args.check:
            if new != text:
                print(f"{page}: generated blocks differ from their sources; run "
                      "python -m iknap_bench.readme", file=sys.stderr)
                bad += 1
            stale = stale_figures(page, args.root, sources)
            if stale:
                print(f"{page}: figures outside the generated blocks that no result file under "
                      f"docs/ holds: {', '.join(stale)}", file=sys.stderr)
                bad += 1
        elif new != text:
            path.write_text(new)
            print(f"{page}: {len(BLOCK.findall(text))} generated blocks written")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
