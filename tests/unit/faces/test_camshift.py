"""Multi-CAMSHIFT on synthetic moving blobs with known tracks."""

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ntuhr_faces.camshift import MultiCamShift, MultiCamShiftConfig, iou
from ntuhr_faces.errors import BadImage

pytestmark = pytest.mark.unit

SHAPE = (240, 320)


def frame(centres, r=14):
    p = np.zeros(SHAPE, np.uint8)
    for x, y in centres:
        cv2.ellipse(p, (int(x), int(y)), (r, int(r * 1.3)), 0, 0, 360, 230, -1)
    return p


def nearest_track(tracks, xy):
    d = [np.hypot(t.box[0] + t.box[2] / 2 - xy[0], t.box[1] + t.box[3] / 2 - xy[1]) for t in tracks]
    return tracks[int(np.argmin(d))], min(d)


def run(paths, config=None):
    """Per frame: {truth index: (track id, distance)} for a list of per-target paths."""
    mc = MultiCamShift(config)
    out = []
    for t in range(len(paths[0])):
        centres = [p[t] for p in paths if p[t] is not None]
        tracks = mc.step(frame(centres))
        live = [tr for tr in tracks if tr.state != "coasting"]
        row = {}
        for k, p in enumerate(paths):
            if p[t] is not None and live:
                tr, d = nearest_track(live, p[t])
                row[k] = (tr.track_id, d)
        out.append((row, tracks))
    return out


@pytest.mark.parametrize("dy", [0, 6, 20])
@pytest.mark.parametrize("levels", [0, 1])
def test_identities_survive_a_crossing(dy, levels):
    T = 60
    a = [(60 + 4 * t, 120) for t in range(T)]
    b = [(300 - 4 * t, 120 + dy) for t in range(T)]
    res = run([a, b], MultiCamShiftConfig(pyramid_levels=levels))
    before = res[5][0]
    after = res[-1][0]
    assert before[0][0] != before[1][0]
    assert after[0][0] == before[0][0] and after[1][0] == before[1][0]
    # away from the crossing every target has a track on it, within a few pixels
    for t in list(range(3, 20)) + list(range(45, T)):
        row, tracks = res[t]
        assert row[0][1] < 5 and row[1][1] < 5
        assert len(tracks) == 2  # no ghost members


def test_members_are_added_and_removed_with_sort_index_compaction():
    T = 40
    a = [(60 + t, 100) for t in range(T)]
    b = [(250, 60) if 5 <= t < 25 else None for t in range(T)]  # appears at 5, vanishes at 25
    c = [(150, 200) if t >= 10 else None for t in range(T)]  # appears at 10
    mc = MultiCamShift(MultiCamShiftConfig(max_missed_frames=3))
    history = []
    for t in range(T):
        centres = [p[t] for p in (a, b, c) if p[t] is not None]
        history.append(mc.step(frame(centres)))
    ids = lambda tracks: [tr.track_id for tr in tracks]  # noqa: E731
    assert len(history[2]) == 1
    assert len(history[7]) == 2
    assert len(history[15]) == 3
    assert [tr.order for tr in history[15]] == [0, 1, 2]
    id_a, id_b, id_c = ids(history[15])
    assert len(history[-1]) == 2 and ids(history[-1]) == [id_a, id_c]
    assert [tr.order for tr in history[-1]] == [0, 1]  # sort indices compacted
    assert id_b not in ids(history[-1])
    # a track id is never reused
    mc.step(frame([a[-1], (250, 60)]))
    assert max(ids(mc.tracks)) > id_c


def test_later_members_ignore_the_windows_of_earlier_ones():
    mc = MultiCamShift()
    mc.add((100, 100, 30, 38))
    mc.add((100, 100, 30, 38))  # a second member started on the same target
    tracks = mc.step(frame([(115, 119)]), detect=False)
    assert tracks[0].state in ("tracking", "occluded") and tracks[0].density > 0.5
    # the second member finds only zeroed probability there: it diverged and coasts
    assert tracks[1].state == "coasting"


def test_divergent_member_is_reinitialised_on_its_target():
    mc = MultiCamShift(MultiCamShiftConfig(max_missed_frames=5))
    tid = mc.add((40, 40, 30, 38))
    mc.step(frame([(55, 59)]))
    # the target jumps further than CamShift can follow: coasting, then re-initialisation
    for _ in range(2):
        tracks = mc.step(frame([(95, 59)]))
    assert [t.track_id for t in tracks] == [tid]
    assert tracks[0].state == "tracking"
    assert abs(tracks[0].box[0] + tracks[0].box[2] / 2 - 95) < 5


def test_empty_frames_remove_everything():
    mc = MultiCamShift(MultiCamShiftConfig(max_missed_frames=2))
    mc.step(frame([(100, 100), (200, 100)]))
    assert len(mc.tracks) == 2
    for _ in range(3):
        mc.step(np.zeros(SHAPE, np.uint8))
    assert mc.tracks == []


@settings(max_examples=25, deadline=None)
@given(
    x=st.integers(30, 290), y=st.integers(30, 210), vx=st.integers(-3, 3), vy=st.integers(-3, 3)
)
def test_single_blob_is_tracked_with_its_box_on_it(x, y, vx, vy):
    mc = MultiCamShift()
    for t in range(12):
        cx = int(np.clip(x + vx * t, 20, 300))
        cy = int(np.clip(y + vy * t, 24, 216))
        tracks = mc.step(frame([(cx, cy)]))
    assert len(tracks) == 1
    truth = (cx - 14, cy - 18, 29, 37)
    assert iou(tracks[0].box, truth) > 0.6
    bx, by, bw, bh = tracks[0].box
    assert 0 <= bx and 0 <= by and bx + bw <= 320 and by + bh <= 240


def test_bad_inputs():
    with pytest.raises(BadImage, match="uint8"):
        MultiCamShift().step(np.zeros(SHAPE, np.float32))
    with pytest.raises(BadImage, match="non-empty"):
        MultiCamShift().step(np.zeros((0, 0), np.uint8))
    with pytest.raises(ValueError, match="positive width"):
        MultiCamShift().add((0, 0, 0, 10))
    mc = MultiCamShift(MultiCamShiftConfig(max_members=1))
    mc.add((0, 0, 5, 5))
    with pytest.raises(ValueError, match="max_members"):
        mc.add((0, 0, 5, 5))
    with pytest.raises(ValueError, match="pyramid_levels"):
        MultiCamShiftConfig(pyramid_levels=5)
    with pytest.raises(KeyError, match="no member"):
        mc.attach_head(99, None)


@pytest.mark.parametrize("divergence", ["keep", "report"])
def test_report_divergence_discards_position_size_and_velocity(divergence):
    """Step 4: a member whose target vanishes coasts on its velocity and comes back at its
    old size ("keep"), or stays where it was last tracked and takes the new blob's CAMSHIFT
    window ("report": "wrong information ... position, size")."""
    mc = MultiCamShift(MultiCamShiftConfig(max_missed_frames=5, velocity_gain=1.0, divergence=divergence))
    tid = mc.add((100 - 14, 100 - 18, 28, 36))
    for x in (104, 108, 112, 116):
        (t,) = mc.step(frame([(x, 100)]))
    last_cx = t.box[0] + t.box[2] / 2
    (lost,) = mc.step(np.zeros(SHAPE, np.uint8))
    assert lost.state == "coasting"
    lost_cx = lost.box[0] + lost.box[2] / 2
    if divergence == "keep":
        assert lost_cx > last_cx + 2  # coasted on
    else:
        assert abs(lost_cx - last_cx) < 1  # stays put, velocity dropped
    (back,) = mc.step(frame([(178, 100)], r=24))  # back, larger, beyond CamShift's reach
    assert back.track_id == tid and back.state == "tracking"
    if divergence == "keep":
        assert back.box[2] == t.box[2]
    else:
        assert back.box[2] > t.box[2] * 1.4


def test_divergence_policy_is_checked():
    with pytest.raises(ValueError, match="divergence"):
        MultiCamShiftConfig(divergence="forget")
