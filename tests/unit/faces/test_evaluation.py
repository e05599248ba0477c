"""Evaluation helpers that need no data (the protocols on real data: test_data.py)."""

import numpy as np
import pytest

from ntuhr_faces.evaluation import partial_auc

pytestmark = pytest.mark.unit


def test_partial_auc_averages_the_rate_over_the_highest_non_face_scores():
    neg = np.arange(200, dtype=float) / 100  # 0.00 .. 1.99; 1 % of them: the top 2 (1.99, 1.98)
    assert partial_auc([3.0, 2.5], neg) == 1.0  # every face above every non-face
    assert partial_auc([0.5, 0.7], neg) == 0.0
    # one face between the two highest non-faces: found at the first, not at the second
    assert partial_auc([1.985, 3.0], neg) == pytest.approx((1.0 + 0.5) / 2)
    # fewer than 1 / max_fpr negatives: the highest one alone
    assert partial_auc([1.0, 3.0], [2.0, 0.0]) == 0.5
    with pytest.raises(ValueError, match="face and non-face scores, got 0 and 2"):
        partial_auc([], [1.0, 2.0])
