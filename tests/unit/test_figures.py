"""The figures in README.md and docs/ are the ones in benchmarks/results (benchmarks/figures.py)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("ntuhr_figures", ROOT / "benchmarks" / "figures.py")
figures = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(figures)

pytestmark = pytest.mark.unit

RESULTS = {
    "stereo": {"sets": [{"name": "tsukuba", "bad1": 2.7612}, {"name": "venus", "bad1": 0.95}],
               "ratio": 2.5, "n": 7, "masks": "official", "beyond_0.5m": {"max": 0.89},
               "counters": {"sim: simulation": {"overruns": 2}}},
}


def test_every_published_figure_matches_its_results_file() -> None:
    results = figures.load_results()
    stale = []
    for doc in figures.documents():
        if doc.is_file():
            _, changed = figures.update(doc.read_text(), results)
            stale += [f"{doc.name}: {spec}: {old} != {new}" for spec, old, new in changed]
    assert not stale, "run benchmarks/figures.py:\n" + "\n".join(stale)


def test_a_marker_is_rewritten_from_the_results() -> None:
    text = "bad-1 <!--fig stereo:sets[name=tsukuba].bad1:.2f-->9.99<!--/fig--> % (x<!--fig stereo:ratio-->2.5<!--/fig-->)"
    new, changed = figures.update(text, RESULTS)
    assert new == "bad-1 <!--fig stereo:sets[name=tsukuba].bad1:.2f-->2.76<!--/fig--> % (x<!--fig stereo:ratio-->2.5<!--/fig-->)"
    assert changed == [("stereo:sets[name=tsukuba].bad1:.2f", "9.99", "2.76")]


@pytest.mark.parametrize(("spec", "text"), [
    ("stereo:sets[1].bad1", "0.95"), ("stereo:n:d", "7"), ("stereo:masks", "official"),
    ("stereo:sets[name=venus].bad1:.0%", "95%"), ("stereo:[beyond_0.5m].max", "0.89"),
    ("stereo:counters[sim: simulation].overruns:d", "2"),
])
def test_paths_and_formats(spec: str, text: str) -> None:
    assert figures.render(spec, RESULTS) == text


@pytest.mark.parametrize(("spec", "match"), [
    ("nosuch:ratio", "no results file"),
    ("stereo:sets[name=kitti].bad1", "0 elements"),
    ("stereo:sets[5].bad1", "no value"),
    ("stereo:sets", "an object"),
    ("stereo", "name:path"),
    ("stereo:ratio!", "cannot read"),
])
def test_bad_markers_are_named(spec: str, match: str) -> None:
    with pytest.raises(figures.FigureError, match=match):
        figures.render(spec, RESULTS)
