"""Write the published figures into README.md and docs/*.md from benchmarks/results/*.json.

    .venv/bin/python benchmarks/figures.py            # rewrite every marked figure in place
    .venv/bin/python benchmarks/figures.py --check    # exit 1 and list the figures that differ

A figure in a Markdown file is a marker pair around its value::

    bad-1 <!--fig stereo:sets[name=tsukuba].variants.asw.bad1_nonocc:.2f-->2.76<!--/fig--> %

``stereo`` names ``benchmarks/results/stereo.json``; the path walks the JSON object: ``.key``
for a member (``[key.with.dots]`` for one whose name has dots), ``[3]`` for a list element, ``[name=tsukuba]`` for the element of a list whose
``name`` member equals ``tsukuba``. The optional last part is a Python format spec (``.2f``,
``.0%``, ``d``); without one a number prints with ``{:g}``. Markers render as nothing on GitHub
and in most viewers, so a reader sees the number, and ``tests/unit/test_figures.py`` fails when
a number in the docs is not the one in its results file.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
MARKER = re.compile(r"<!--fig (?P<spec>[^>]*?)-->(?P<value>.*?)<!--/fig-->", re.DOTALL)
_STEP = re.compile(r"\.(?P<key>[A-Za-z0-9_\-]+)|\[(?P<index>-?\d+)\]|\[(?P<field>[A-Za-z0-9_]+)=(?P<match>[^\]]+)\]"
                   r"|\[(?P<literal>[^\]=]+)\]")


class FigureError(ValueError):
    """A marker that names no results file, no value, or a malformed path."""


def documents(root: Path = ROOT) -> list[Path]:
    """The Markdown files whose figures come from results files."""
    return [root / "README.md", *sorted((root / "docs").glob("*.md")), root / "benchmarks" / "README.md"]


def lookup(data: Any, path: str) -> Any:
    """The value at ``path`` (``.a.b[2][name=x]``) inside a parsed JSON document."""
    pos = 0
    node = data
    while pos < len(path):
        m = _STEP.match(path, pos)
        if m is None:
            raise FigureError(f"cannot read the path {path!r} at {path[pos:]!r}")
        try:
            if m["key"] is not None or m["literal"] is not None:
                node = node[m["key"] if m["key"] is not None else m["literal"]]
            elif m["index"] is not None:
                node = node[int(m["index"])]
            else:
                hits = [e for e in node if isinstance(e, dict) and str(e.get(m["field"])) == m["match"]]
                if len(hits) != 1:
                    raise FigureError(f"{len(hits)} elements with {m['field']}={m['match']} in {path!r}")
                node = hits[0]
        except (KeyError, IndexError, TypeError):
            raise FigureError(f"no value at {path!r} (stopped at {path[:m.end()]!r})") from None
        pos = m.end()
    return node


def _split_spec(spec: str) -> list[str]:
    """``spec`` cut at its colons outside brackets (a bracketed key may hold one:
    ``node_counters[ntuhr_sim: simulation]``)."""
    parts, depth, start = [], 0, 0
    for i, ch in enumerate(spec):
        if ch == "[":
            depth += 1
        elif ch == "]":
            depth = max(0, depth - 1)
        elif ch == ":" and depth == 0:
            parts.append(spec[start:i])
            start = i + 1
    parts.append(spec[start:])
    return parts


def render(spec: str, results: dict[str, Any]) -> str:
    """The text a marker's spec stands for (``name:path[:format]``)."""
    parts = _split_spec(spec.strip())
    if len(parts) not in (2, 3):
        raise FigureError(f"a figure is name:path[:format], not {spec!r}")
    name, path = parts[0], parts[1]
    fmt = parts[2] if len(parts) == 3 else ""
    if name not in results:
        raise FigureError(f"no results file benchmarks/results/{name}.json for the figure {spec!r}")
    value = lookup(results[name], "." + path if not path.startswith((".", "[")) else path)
    if isinstance(value, (dict, list)):
        raise FigureError(f"{spec!r} names an object, not a value")
    if fmt:
        return format(value, fmt)
    return format(value, "g") if isinstance(value, float) else str(value)


def load_results(folder: Path = RESULTS) -> dict[str, Any]:
    return {p.stem: json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))}


def update(text: str, results: dict[str, Any]) -> tuple[str, list[tuple[str, str, str]]]:
    """``text`` with every marked figure rewritten, and the (spec, old, new) that changed."""
    changed: list[tuple[str, str, str]] = []

    def repl(m: re.Match[str]) -> str:
        new = render(m["spec"], results)
        if new != m["value"]:
            changed.append((m["spec"], m["value"], new))
        return f"<!--fig {m['spec']}-->{new}<!--/fig-->"

    return MARKER.sub(repl, text), changed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="change nothing; exit 1 if a figure differs")
    args = ap.parse_args(argv)
    results = load_results()
    stale = 0
    for doc in documents():
        if not doc.is_file():
            continue
        try:
            new, changed = update(doc.read_text(), results)
        except FigureError as exc:
            print(f"{doc.relative_to(ROOT)}: {exc}", file=sys.stderr)
            return 2
        for spec, old, value in changed:
            print(f"{doc.relative_to(ROOT)}: {spec}: {old!r} -> {value!r}")
        stale += len(changed)
        if changed and not args.check:
            doc.write_text(new)
    if args.check and stale:
        print(f"{stale} figure(s) differ from benchmarks/results: run benchmarks/figures.py", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
