"""Map files: ROS map_server YAML + PGM (read and written back), Moving AI maps and scenarios."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ntuhr_common.errors import MapError
from ntuhr_common.maps import (
    load_map,
    load_movingai_map,
    load_ros_map,
    load_scenarios,
    movingai_cell_to_world,
    read_pgm,
)

pytestmark = pytest.mark.unit


def write_pgm(path: Path, img: np.ndarray, *, ascii_: bool = False, comment: bool = True) -> None:
    h, w = img.shape
    head = "P2" if ascii_ else "P5"
    text = f"{head}\n" + ("# written by a test\n" if comment else "") + f"{w} {h}\n255\n"
    if ascii_:
        path.write_text(text + "\n".join(" ".join(str(v) for v in row) for row in img) + "\n")
    else:
        path.write_bytes(text.encode() + img.astype(np.uint8).tobytes())


def write_yaml(path: Path, image: str, **over: object) -> None:
    meta = {"image": image, "mode": "trinary", "resolution": 0.1, "origin": [-1.0, 2.0, 0.0],
            "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196}
    meta.update(over)
    lines = [f"{k}: {v}" for k, v in meta.items()]
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture
def ros_map(tmp_path: Path) -> Path:
    img = np.full((4, 5), 254, dtype=np.uint8)
    img[0, 0] = 0  # top-left pixel occupied
    img[3, 4] = 205  # bottom-right pixel unknown
    write_pgm(tmp_path / "m.pgm", img)
    write_yaml(tmp_path / "m.yaml", "m.pgm")
    return tmp_path / "m.yaml"


def test_ros_map_rows_flip_so_row0_is_bottom(ros_map: Path) -> None:
    m = load_ros_map(ros_map)
    assert m.data.shape == (4, 5)
    assert m.resolution == pytest.approx(0.1)
    assert (m.origin_x, m.origin_y) == (-1.0, 2.0)
    assert m.data[3, 0] == 100  # the image's top-left is the map's top row
    assert m.data[0, 4] == -1
    assert (m.data == 0).sum() == 18
    # world position of the occupied pixel: origin + res * (col + 0.5, H - 1 - row + 0.5)
    assert m.world_to_cell(-1.0 + 0.05, 2.0 + 0.35) == (3, 0)


def test_ros_map_negate_and_ascii(tmp_path: Path) -> None:
    img = np.array([[0, 255], [128, 0]], dtype=np.uint8)
    write_pgm(tmp_path / "a.pgm", img, ascii_=True)
    write_yaml(tmp_path / "a.yaml", "a.pgm", negate=1)
    m = load_map(tmp_path / "a.yaml")
    # negate: occ = p / 255; 0 -> free, 255 -> occupied, 128 -> unknown; rows flipped
    np.testing.assert_array_equal(m.data, [[-1, 0], [0, 100]])


def test_ros_map_scale_mode(tmp_path: Path) -> None:
    img = np.array([[0, 255, 140]], dtype=np.uint8)  # occ = 1.0, 0.0, 0.451
    write_pgm(tmp_path / "s.pgm", img)
    write_yaml(tmp_path / "s.yaml", "s.pgm", mode="scale", free_thresh=0.25)
    m = load_map(tmp_path / "s.yaml")
    assert m.data[0, 0] == 100 and m.data[0, 1] == 0
    assert 0 < m.data[0, 2] < 100


def test_unknown_cells_blocked_unless_asked(ros_map: Path) -> None:
    m = load_map(ros_map)
    row, col = m.world_to_cell(-1.0 + 0.45, 2.05)
    assert m.blocked()[row, col] and not m.blocked(unknown_is_blocked=False)[row, col]


@pytest.mark.parametrize(
    ("yaml_text", "match"),
    [
        ("image: m.pgm\nresolution: 0.1\n", "missing required key 'origin'"),
        ("image: m.pgm\nresolution: -1\norigin: [0, 0, 0]\n", "resolution -1.0 must be positive"),
        ("image: m.pgm\nresolution: 0.1\norigin: [0, 0]\n", r"origin must be \[x, y, yaw\]"),
        ("image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nfree_thresh: 0.9\n", "free_thresh"),
        ("image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nmode: fancy\n", "unknown mode 'fancy'"),
        ("image: nothere.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n", "does not exist"),
        ("- just\n- a list\n", "expected a mapping"),
        ("image: [unclosed\n", "not valid YAML"),
        ("image: m.pgm\nresolution: abc\norigin: [0, 0, 0]\n", "must be numbers"),
    ],
)
def test_bad_ros_yaml(tmp_path: Path, yaml_text: str, match: str) -> None:
    write_pgm(tmp_path / "m.pgm", np.zeros((2, 2), np.uint8))
    (tmp_path / "bad.yaml").write_text(yaml_text)
    with pytest.raises(MapError, match=match):
        load_map(tmp_path / "bad.yaml")


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (b"P6\n2 2\n255\n" + bytes(12), "not a PGM file"),
        (b"P5\n2 2\n255\n" + bytes(2), "PGM body has 2 bytes, 4 expected"),
        (b"P5\n2", "truncated PGM header"),
        (b"P5\n0 2\n255\n", "bad PGM size"),
    ],
)
def test_bad_pgm(tmp_path: Path, content: bytes, match: str) -> None:
    (tmp_path / "x.pgm").write_bytes(content)
    with pytest.raises(MapError, match=match):
        read_pgm(tmp_path / "x.pgm")


def test_resolution_contradicting_yaml(ros_map: Path) -> None:
    with pytest.raises(MapError, match="contradicts"):
        load_map(ros_map, resolution=0.5)


def test_unknown_extension(tmp_path: Path) -> None:
    (tmp_path / "m.txt").write_text("x")
    with pytest.raises(MapError, match="unknown map format '.txt'"):
        load_map(tmp_path / "m.txt")


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(MapError, match="cannot read"):
        load_map(tmp_path / "nope.map")


MOVINGAI = "type octile\nheight 3\nwidth 4\nmap\n@...\n.T..\n..GS\n"


def test_movingai_map_flipped_and_scaled(tmp_path: Path) -> None:
    (tmp_path / "t.map").write_text(MOVINGAI)
    m = load_movingai_map(tmp_path / "t.map", resolution=0.2)
    assert m.data.shape == (3, 4) and m.resolution == 0.2
    # file row 0 (top) is map row 2; '@' at file (x=0, y=0), 'T' at (x=1, y=1)
    assert m.data[2, 0] == 100 and m.data[1, 1] == 100
    assert (m.data == 100).sum() == 2
    x, y = movingai_cell_to_world(m, 0, 0)
    assert (x, y) == pytest.approx((0.1, 0.5))
    assert m.world_to_cell(x, y) == (2, 0)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("type octile\nheight 2\nwidth 2\n", "no 'map' line"),
        ("type octile\nheight 2\nwidth 2\n..\n..\n", r"bad header line '\.\.' \(expected 'key value' or 'map'\)"),
        ("type octile\nheight x\nwidth 2\nmap\n..\n..\n", "integer 'height' and 'width'"),
        ("type octile\nheight 3\nwidth 2\nmap\n..\n..\n", "expected 3 rows"),
        ("type octile\nheight 2\nwidth 2\nmap\n..\n...\n", "map row 1 has 3 characters, 2 expected"),
        ("type octile\nheight 2\nwidth 2\nmap\n..\n.?\n", r"unknown terrain '\?' at row 1, column 1"),
        ("type octile\nheight 2 3\nwidth 2\nmap\n..\n..\n", "bad header line"),
    ],
)
def test_bad_movingai(tmp_path: Path, text: str, match: str) -> None:
    (tmp_path / "b.map").write_text(text)
    with pytest.raises(MapError, match=match):
        load_map(tmp_path / "b.map")


def test_movingai_bad_resolution(tmp_path: Path) -> None:
    (tmp_path / "t.map").write_text(MOVINGAI)
    with pytest.raises(MapError, match="resolution 0.0 must be a positive number"):
        load_map(tmp_path / "t.map", resolution=0.0)


def test_scenarios(tmp_path: Path) -> None:
    (tmp_path / "t.map.scen").write_text("version 1\n0\tmaps/t.map\t4\t3\t1\t0\t3\t2\t3.41421\n\n")
    (sc,) = load_scenarios(tmp_path / "t.map.scen")
    assert sc.start_xy == (1, 0) and sc.goal_xy == (3, 2) and sc.optimal_length == pytest.approx(3.41421)
    (tmp_path / "t.map").write_text(MOVINGAI)
    m = load_map(tmp_path / "t.map", resolution=1.0)
    assert sc.start_world(m) == pytest.approx((1.5, 2.5))
    assert sc.goal_world(m) == pytest.approx((3.5, 0.5))


@pytest.mark.parametrize(
    ("text", "match"),
    [("0\tm\t1\t1\t0\t0\t0\t0\t0\n", "starts with 'version 1'"),
     ("version 1\n0\tm\t1\t1\t0\t0\t0\t0\n", "expected 9 fields, found 8"),
     ("version 1\n0\tm\t1\t1\ta\t0\t0\t0\t0\n", "non-numeric field")],
)
def test_bad_scenarios(tmp_path: Path, text: str, match: str) -> None:
    (tmp_path / "b.scen").write_text(text)
    with pytest.raises(MapError, match=match):
        load_scenarios(tmp_path / "b.scen")


def test_saved_map_reads_back_cell_for_cell(tmp_path: Path) -> None:
    from ntuhr_common.maps import save_ros_map
    from ntuhr_common.types import OccupancyMap

    rng = np.random.default_rng(5)
    data = rng.choice(np.array([-1, 0, 100], dtype=np.int8), size=(7, 11))
    omap = OccupancyMap(data=data, resolution=0.05, origin_x=-1.25, origin_y=0.5, origin_yaw=0.0)
    image = save_ros_map(omap, tmp_path / "saved.yaml")
    assert image == tmp_path / "saved.pgm" and read_pgm(image).shape == (7, 11)
    back = load_map(tmp_path / "saved.yaml")
    assert np.array_equal(back.data, data)
    assert (back.resolution, back.origin_x, back.origin_y) == (0.05, -1.25, 0.5)
    with pytest.raises(MapError, match="saved as a .yaml"):
        save_ros_map(omap, tmp_path / "saved.pgm")


def test_write_pgm_refuses_what_is_not_an_8_bit_picture(tmp_path: Path) -> None:
    from ntuhr_common.maps import write_pgm

    with pytest.raises(MapError, match=r"uint8 array, got float64 \(2, 2\)"):
        write_pgm(tmp_path / "x.pgm", np.zeros((2, 2)))
    with pytest.raises(MapError, match=r"got uint8 \(2, 2, 3\)"):
        write_pgm(tmp_path / "x.pgm", np.zeros((2, 2, 3), np.uint8))
