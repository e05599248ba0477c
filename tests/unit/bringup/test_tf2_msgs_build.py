"""The tf2_msgs build step of ./run: skipped in one line without a compiler, stamped, the
wheel builder's paths fixed (the build itself runs at install time, not in the suite)."""

from __future__ import annotations

import sys
import sysconfig

import pytest

from ntuhr_bringup import tf2_msgs_build as b

pytestmark = pytest.mark.unit


@pytest.fixture
def fake_venv(tmp_path, monkeypatch):
    monkeypatch.setattr(b, "_venv", lambda: tmp_path)
    monkeypatch.setattr(b, "_site_packages", lambda: tmp_path / "site-packages")
    (tmp_path / "site-packages").mkdir()
    return tmp_path


def test_no_compiler_is_one_line_and_marks_the_venv(fake_venv, monkeypatch, capsys):
    monkeypatch.setattr(b, "compiler", lambda: None)
    monkeypatch.setattr(sys, "base_prefix", "/not-this-venv")
    assert b.build() == 0
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no C compiler found" in err and "without /tf" in err
    assert b.stamp_path().read_text().startswith("skipped: no C compiler")
    assert not b.is_built()


def test_a_matching_stamp_and_the_package_skip_the_build(fake_venv, monkeypatch):
    pkg = fake_venv / "site-packages" / "tf2_msgs" / "msg"
    pkg.mkdir(parents=True)
    (pkg / "_tf_message.py").write_text("")
    b.stamp_path().write_text(b.wanted_stamp() + "\n")
    monkeypatch.setattr(b, "_run", lambda *a, **k: pytest.fail("nothing may run"))
    assert b.is_built() and b.build() == 0
    b.stamp_path().write_text("an older build\n")
    assert not b.is_built()


def test_the_wheel_builders_paths_are_replaced(fake_venv):
    import numpy

    f = fake_venv / "share" / "rclpy" / "cmake" / "exportTargets.cmake"
    f.parent.mkdir(parents=True)
    f.write_text('INTERFACE_INCLUDE_DIRECTORIES "/opt/python/cp311-cp311/include/python3.11;'
                 '/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"\n')
    assert b.fix_cmake_paths(fake_venv) == 1
    text = f.read_text()
    assert "/opt/python" not in text
    assert sysconfig.get_paths()["include"] in text and numpy.get_include() in text
    assert b.fix_cmake_paths(fake_venv) == 0  # idempotent


def test_the_message_is_upstreams():
    assert b.TFMESSAGE_MSG == "geometry_msgs/TransformStamped[] transforms\n"


def test_the_built_type_has_jazzys_hash():
    """The installed definition hashes as Jazzy's tf2_msgs/msg/TFMessage (what rosbags, a stock
    RViz and ros2 bag expect); skipped where ./run could not build it."""
    import json
    from pathlib import Path

    f = Path(sys.prefix) / "share" / "tf2_msgs" / "msg" / "TFMessage.json"
    if not f.is_file():
        pytest.skip("tf2_msgs is not built in this venv")
    hashes = json.loads(f.read_text())["type_hashes"]
    own = next(h["hash_string"] for h in hashes if h["type_name"] == "tf2_msgs/msg/TFMessage")
    assert own == b.JAZZY_TYPE_HASH
    from ntuhr_bringup.bags import typestore

    assert typestore().hash_rihs01("tf2_msgs/msg/TFMessage") == b.JAZZY_TYPE_HASH
