"""Head pose from a <view>/<image> folder layout with any number of views."""

import cv2
import numpy as np
import pytest

from ntuhr_faces.errors import NoTrainingData
from ntuhr_faces.pose_views import cross_validate_pose_views, load_pose_views, train_pose_views
from ntuhr_faces.synthetic import synthetic_face

pytestmark = pytest.mark.unit

# 21 views as in the report: 7 pan x 3 tilt steps, drawn as shifts of the face in its crop
VIEWS = [(f"pan{p:+d}_tilt{t:+d}", 3 * p, 4 * t) for t in (-1, 0, 1) for p in range(-3, 4)]


def write_views(root, per_view=6, seed=0):
    rng = np.random.default_rng(seed)
    for name, dx, dy in VIEWS:
        for k in range(per_view):
            face = synthetic_face(k % 4, rng)
            m = np.float32([[1, 0, dx], [0, 1, dy]])
            img = cv2.warpAffine(face, m, (face.shape[1], face.shape[0]), borderValue=40)
            (root / name / f"person{k % 4}").mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(root / name / f"person{k % 4}" / f"{k}.png"), img)


def test_a_21_view_set_trains_21_views(tmp_path):
    write_views(tmp_path)
    views, items = load_pose_views(tmp_path)
    assert len(views) == 21 and len(items) == 21 * 6
    pc = train_pose_views(tmp_path, np.random.default_rng(0))
    assert pc.views == views and sorted(pc.n_train) == sorted(views)
    r = cross_validate_pose_views(tmp_path, np.random.default_rng(0), folds=3)
    assert r["n_views"] == 21 and r["accuracy"] >= 0.8  # chance: 1/21


def test_bad_layouts(tmp_path):
    with pytest.raises(NoTrainingData, match="does not exist"):
        load_pose_views(tmp_path / "none")
    (tmp_path / "only").mkdir()
    cv2.imwrite(str(tmp_path / "only" / "a.png"), np.zeros((8, 8), np.uint8))
    with pytest.raises(NoTrainingData, match="at least two"):
        load_pose_views(tmp_path)
    with pytest.raises(ValueError, match="folds"):
        cross_validate_pose_views(tmp_path, np.random.default_rng(0), folds=1)
