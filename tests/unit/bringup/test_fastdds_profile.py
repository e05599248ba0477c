"""The shipped Fast DDS profiles (ntuhr_bringup/config): loopback only, and a shared-memory
segment that holds the stack's large messages with room to spare."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

from ntuhr_bringup.env import LOOPBACK_PROFILE, LOOPBACK_UDP_PROFILE

pytestmark = pytest.mark.unit

NS = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
#: the largest messages of the default bringup: /depth and /disparity (320x240 float32)
DEPTH_BYTES = 320 * 240 * 4


def _transports(path):
    root = ET.parse(path).getroot()
    return {d.findtext("f:transport_id", namespaces=NS): d
            for d in root.iterfind("f:transport_descriptors/f:transport_descriptor", NS)}


def test_every_udp_transport_is_bound_to_loopback():
    for path in (LOOPBACK_PROFILE, LOOPBACK_UDP_PROFILE):
        for d in _transports(path).values():
            if d.findtext("f:type", namespaces=NS) == "UDPv4":
                assert [a.text for a in d.iterfind("f:interfaceWhiteList/f:address", NS)] == ["127.0.0.1"]


def test_the_shared_memory_segment_holds_several_depth_images():
    """A writer's segment keeps each message until every reader has taken it: with Fast DDS's
    default 512 KiB it held one /depth image, and best-effort readers lost about a third of
    /depth in the full bringup (benchmarks/soak.py, docs/realtime.md)."""
    shm = [d for d in _transports(LOOPBACK_PROFILE).values() if d.findtext("f:type", namespaces=NS) == "SHM"]
    assert len(shm) == 1
    assert int(shm[0].findtext("f:segment_size", namespaces=NS)) >= 8 * DEPTH_BYTES
    assert not [d for d in _transports(LOOPBACK_UDP_PROFILE).values() if d.findtext("f:type", namespaces=NS) == "SHM"]
