"""Map loaders and the configuration space."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ntuhr_planning.errors import MapError
from ntuhr_planning.grid import (
    ConfigurationSpace,
    footprint_kernel,
    inflate,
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
    assert not ConfigurationSpace(m, footprint_radius_m=0).point_free(-1.0 + 0.45, 2.05)
    assert ConfigurationSpace(m, footprint_radius_m=0, unknown_is_free=True).point_free(-1.0 + 0.45, 2.05)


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


def brute_inflate(blocked: np.ndarray, r: float) -> np.ndarray:
    """Exact definition: blocked if the disc at the cell centre overlaps an obstacle square."""
    out = blocked.copy()
    obs = np.argwhere(blocked)
    for rr, cc in np.ndindex(blocked.shape):
        if obs.size:
            gap = np.maximum(np.abs(obs - (rr, cc)) - 0.5, 0.0)
            if (np.hypot(gap[:, 0], gap[:, 1]) < r).any():
                out[rr, cc] = True
    return out


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    radius=st.floats(0.0, 4.0),
    density=st.floats(0.0, 0.2),
)
def test_inflate_equals_brute_force(seed: int, radius: float, density: float) -> None:
    rng = np.random.default_rng(seed)
    blocked = rng.random((14, 17)) < density
    np.testing.assert_array_equal(inflate(blocked, radius), brute_inflate(blocked, radius))


def test_one_cell_door_closes_for_a_wider_robot() -> None:
    wall = np.zeros((9, 9), dtype=bool)
    wall[:, 4] = True
    wall[4, 4] = False  # a door one cell wide
    assert not inflate(wall, 0.49)[4, 4]
    assert inflate(wall, 0.51)[4, 4]  # the robot is wider than the door


def test_kernel_is_symmetric_and_contains_centre() -> None:
    k = footprint_kernel(2.4)
    assert k.shape == (7, 7) and k[3, 3] == 1
    np.testing.assert_array_equal(k, k.T)
    np.testing.assert_array_equal(k, k[::-1])


@pytest.mark.parametrize(("radius", "match"), [(-1.0, "must be finite and >= 0"), (math.nan, "must be finite")])
def test_inflate_bad_radius(radius: float, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        inflate(np.zeros((3, 3), bool), radius)


def test_inflate_rejects_3d() -> None:
    with pytest.raises(ValueError, match="must be 2-D"):
        inflate(np.zeros((3, 3, 3), bool), 1.0)


def test_cspace_points_and_segments() -> None:
    from ntuhr_common.types import OccupancyMap

    data = np.zeros((20, 20), np.int8)
    data[:, 10] = 100
    cs = ConfigurationSpace(OccupancyMap(data, 0.1), footprint_radius_m=0.12)
    assert cs.point_free(0.5, 0.5)
    assert not cs.point_free(0.95, 0.5)  # within 0.12 m of the wall at x 1.0..1.1
    assert not cs.point_free(-0.1, 0.5)  # outside the map
    assert cs.segment_free((0.2, 0.2), (0.2, 1.8))
    assert not cs.segment_free((0.2, 0.2), (1.8, 0.2))
    with pytest.raises(ValueError, match="footprint radius -0.1"):
        ConfigurationSpace(OccupancyMap(data, 0.1), footprint_radius_m=-0.1)


def brute_point_free(blocked: np.ndarray, res: float, radius: float, x: float, y: float) -> bool:
    """The definition: the disc at (x, y) stays in the map and overlaps no obstacle square."""
    h, w = blocked.shape
    if min(x, y, w * res - x, h * res - y) < radius:  # the map's border is a wall
        return False
    for r, c in np.argwhere(blocked):
        dx = max(c * res - x, 0.0, x - (c + 1) * res)
        dy = max(r * res - y, 0.0, y - (r + 1) * res)
        if dx * dx + dy * dy < radius * radius:
            return False
    return True


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), radius=st.one_of(st.just(0.0), st.floats(0.01, 0.4)), res=st.sampled_from([0.05, 0.1, 0.25]))
def test_exact_footprint_check_equals_the_definition(seed: int, radius: float, res: float) -> None:
    from ntuhr_common.types import OccupancyMap

    rng = np.random.default_rng(seed)
    data = np.where(rng.random((12, 14)) < 0.1, 100, 0).astype(np.int8)
    cs = ConfigurationSpace(OccupancyMap(data, res), footprint_radius_m=radius)
    pts = rng.uniform(-0.1, 1.1, (200, 2)) * (14 * res, 12 * res)
    fast = cs.points_free(pts)
    scalar = cs.point_checker()
    for (x, y), f in zip(pts, fast, strict=True):
        truth = brute_point_free(cs.raw_blocked, res, radius, x, y) if radius > 0 else bool(
            0 <= x < 14 * res and 0 <= y < 12 * res and not cs.raw_blocked[int(y // res), int(x // res)]
        )
        assert f == truth and scalar(x, y) == truth, (x, y)
    # cell centres: `blocked` is the same test at the centres (except exact ties, where the
    # clearance equals the radius and rounding decides)
    rr, cc = np.indices(cs.shape)
    centres = np.stack([(cc + 0.5) * res, (rr + 0.5) * res], axis=-1)
    obs = np.argwhere(cs.raw_blocked)
    gap = np.full(cs.shape, np.inf)
    for r_, c_ in obs:
        g = np.hypot(np.maximum(np.abs(rr - r_) - 0.5, 0), np.maximum(np.abs(cc - c_) - 0.5, 0)) * res
        gap = np.minimum(gap, g)
    border = np.minimum(np.minimum(rr + 0.5, 12 - rr - 0.5), np.minimum(cc + 0.5, 14 - cc - 0.5)) * res
    clearance = np.minimum(gap, border)
    clear_cut = np.abs(clearance - radius) > 1e-9
    np.testing.assert_array_equal((~cs.points_free(centres))[clear_cut], cs.blocked[clear_cut])
