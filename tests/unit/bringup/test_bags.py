"""``ntuhr_bringup.bags``: the recorder's contract table is the README's interface contract."""

from __future__ import annotations

import re

import pytest

from ntuhr_bringup.bags import CONTRACT_TOPICS, TopicQos, typestore
from tests.conftest import REPO

pytestmark = pytest.mark.unit

QOS_NAMES = {
    "sensor": TopicQos(reliable=True, transient_local=False, depth=5),
    "default": TopicQos(reliable=True, transient_local=False, depth=10),
    "latched": TopicQos(reliable=True, transient_local=True, depth=1),
    "stream": TopicQos(reliable=True, transient_local=False, depth=100),
}


def _readme_contract() -> dict[str, tuple[str, TopicQos]]:
    text = (REPO / "README.md").read_text()
    table = text.split("## Interface contract", 1)[1].split("\n\n**", 1)[0]
    rows = {}
    for line in table.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 5 or not cells[0].startswith("`/"):
            continue
        pkg, name = cells[1].split()[0].split("/")
        for topic in re.findall(r"`(/[^`]+)`", cells[0]):
            rows[topic] = (f"{pkg}/msg/{name}", QOS_NAMES[cells[3]])
    return rows


def test_contract_topics_are_the_readme_table() -> None:
    readme = _readme_contract()
    assert len(readme) >= 15  # the table was found and read
    assert CONTRACT_TOPICS == readme


def test_contract_types_are_in_the_bag_type_store() -> None:
    missing = [t for t, (msgtype, _) in CONTRACT_TOPICS.items() if msgtype not in typestore().fielddefs]
    assert missing == []
