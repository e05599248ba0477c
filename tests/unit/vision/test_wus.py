"""Winner-update search: the k best disparities equal an exhaustive block-SAD search's."""

from __future__ import annotations

import numpy as np
import pytest

from ntuhr_common.errors import ConfigError
from ntuhr_vision.errors import InvalidImageError
from ntuhr_vision.evaluation import load_set, resized_pair
from ntuhr_vision.synthetic import plane_pair, step_pair
from ntuhr_vision.wus import cell_sums, wus_candidates, wus_padding

pytestmark = pytest.mark.unit

NONE = np.iinfo(np.int64).max


def exhaustive(left: np.ndarray, right: np.ndarray, dmin: int, nd: int, levels: int, k: int):
    """Every block SAD (numpy, no bound), sorted by (cost, disparity): the reference."""
    h, w = left.shape[:2]
    b = 1 << levels
    pad = wus_padding(levels, dmin + nd - 1)
    pl = cell_sums(left, 0, pad)[0].astype(np.int64)
    pr = cell_sums(right, 0, pad)[0].astype(np.int64)
    top, left_pad = pad[0], pad[2]
    costs = np.full((h, w, nd), NONE, np.int64)
    rows = top - b // 2 + np.arange(h)
    cols = left_pad - b // 2 + np.arange(w)
    for j in range(nd):
        d = dmin + j
        ad = np.abs(pl[:, :, d:] - pr[:, :, :-d or None]).sum(axis=0)  # left col c vs right c - d
        # block sums of ad anchored at (row, col - d) in ad's coordinates
        ii = np.zeros((ad.shape[0] + 1, ad.shape[1] + 1), np.int64)
        ii[1:, 1:] = ad.cumsum(0).cumsum(1)
        r, c = rows[:, None], cols[None, :] - d
        block = ii[r + b, c + b] - ii[r, c + b] - ii[r + b, c] + ii[r, c]
        costs[:, :, j] = np.where(np.arange(w)[None, :] >= d, block, NONE)
    order = np.argsort(costs, axis=2, kind="stable")[:, :, :k]
    best = np.take_along_axis(costs, order, axis=2)
    return np.where(best < NONE, order + dmin, -1), np.where(best < NONE, best, 0)


@pytest.mark.parametrize(("levels", "k", "dmin", "nd"), [(1, 1, 0, 16), (2, 3, 0, 24), (3, 4, 5, 20),
                                                         (4, 2, 0, 12), (2, 16, 2, 18)])
def test_winner_update_equals_the_exhaustive_search_on_synthetic_pairs(levels, k, dmin, nd) -> None:
    for pair in (step_pair(6.0, 15.0, size=(72, 40), rng=np.random.default_rng(levels)),
                 plane_pair(9.5, size=(64, 36), rng=np.random.default_rng(k))):
        got = wus_candidates(pair.left, pair.right, dmin, nd, levels, k)
        want_d, want_c = exhaustive(pair.left, pair.right, dmin, nd, levels, k)
        np.testing.assert_array_equal(got.disparities, want_d)
        np.testing.assert_array_equal(got.costs, want_c)
        assert 0 < got.search_fraction <= 1


def test_flat_images_tie_everywhere_and_ties_go_to_the_smaller_disparity() -> None:
    flat = np.full((20, 30, 3), 90, np.uint8)
    got = wus_candidates(flat, flat, 0, 8, 2, 3)
    want_d, _ = exhaustive(flat, flat, 0, 8, 2, 3)
    np.testing.assert_array_equal(got.disparities, want_d)
    assert got.disparities[5, 20].tolist() == [0, 1, 2]


def test_cell_sums_bound_the_block_sad_level_by_level() -> None:
    """The lower bounds the search relies on: coarser cell sums never exceed the finer ones."""
    rng = np.random.default_rng(3)
    a, b = (rng.integers(0, 256, (24, 24, 3), dtype=np.uint8) for _ in range(2))
    ca, cb = cell_sums(a, 3, (0, 8, 0, 8)), cell_sums(b, 3, (0, 8, 0, 8))
    for r0, c0 in [(0, 0), (5, 9), (16, 16)]:
        bounds = []
        for lev in range(3, -1, -1):
            s = 1 << lev
            cells = [(ca[lev, :, r0 + i, c0 + j] - cb[lev, :, r0 + i, c0 + j])
                     for i in range(0, 8, s) for j in range(0, 8, s)]
            bounds.append(int(np.abs(np.array(cells)).sum()))
        full = int(np.abs(a[r0:r0 + 8, c0:c0 + 8].astype(int) - b[r0:r0 + 8, c0:c0 + 8]).sum()) if (
            r0 + 8 <= 24 and c0 + 8 <= 24) else None
        assert bounds == sorted(bounds)
        if full is not None:
            import cv2

            ya = cv2.cvtColor(a, cv2.COLOR_RGB2YCrCb).astype(int)[r0:r0 + 8, c0:c0 + 8]
            yb = cv2.cvtColor(b, cv2.COLOR_RGB2YCrCb).astype(int)[r0:r0 + 8, c0:c0 + 8]
            assert bounds[-1] == np.abs(ya - yb).sum()


@pytest.mark.data
@pytest.mark.parametrize("name", ["tsukuba", "venus", "motorcycle"])
def test_winner_update_is_exact_on_real_pairs(shared_data, name: str) -> None:
    folder = shared_data / "stereo" / name
    if not folder.is_dir():
        pytest.skip(f"{folder} missing")
    left, right = (im[:120] for im in resized_pair(load_set(folder), (320, 240)))  # top half
    got = wus_candidates(np.ascontiguousarray(left), np.ascontiguousarray(right), 0, 64, 2, 4)
    want_d, want_c = exhaustive(left, right, 0, 64, 2, 4)
    np.testing.assert_array_equal(got.disparities, want_d)
    np.testing.assert_array_equal(got.costs, want_c)
    assert got.search_fraction < 0.9  # the bounds do prune on real images


def test_bad_inputs_raise() -> None:
    a = np.zeros((20, 30, 3), np.uint8)
    with pytest.raises(InvalidImageError, match="uint8"):
        wus_candidates(a, a[:, :20], 0, 8, 2, 2)
    with pytest.raises(ConfigError, match="levels"):
        wus_candidates(a, a, 0, 8, 5, 2)
    with pytest.raises(ConfigError, match="k 0"):
        wus_candidates(a, a, 0, 8, 2, 0)
