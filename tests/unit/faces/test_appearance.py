"""The adaptive appearance member and the OTB one-pass protocol on generated video."""

import json

import cv2
import numpy as np
import pytest

from ntuhr_bringup.cli import main
from ntuhr_faces.appearance import AppearanceConfig, AppearanceModel
from ntuhr_faces.errors import BadImage
from ntuhr_faces.sequence import otb_scores, track_sequence
from ntuhr_faces.skin import SkinModel
from ntuhr_faces.synthetic import SKIN_BGR, face_video

pytestmark = pytest.mark.unit

def video(n=40, grey=False, seed=0):
    return face_video(n, grey, seed)


def test_otb_scores_by_hand():
    truth = np.array([[0, 0, 10, 10]] * 4, float)
    boxes = truth.copy()
    boxes[1] = (5, 0, 10, 10)  # IoU 1/3, centre 5 px off
    boxes[2] = (30, 30, 10, 10)  # IoU 0, 42 px off
    s = otb_scores(boxes[:3], truth)  # frame 4 has no box: a failure
    assert s["success_rate"] == pytest.approx(1 / 4)
    assert s["precision_20px"] == pytest.approx(2 / 4)
    # threshold 0: frames 1, 2 count; 0.05..0.3 (6 thresholds): frames 1, 2; 0.35..0.95: frame 1; 1.0: none
    assert s["success_auc"] == pytest.approx((2 * 7 + 1 * 13) / 4 / 21)
    with pytest.raises(ValueError, match="non-empty"):
        otb_scores(boxes, np.zeros((0, 4)))


@pytest.mark.parametrize("grey", [False, True])
def test_adaptive_member_follows_a_growing_face_past_a_skin_coloured_hand(grey):
    frames, truth = video(grey=grey)
    res = track_sequence(frames, truth[0], None, "adaptive")
    s = otb_scores(res.boxes, truth)
    assert s["success_rate"] >= 0.9 and s["precision_20px"] == 1.0
    assert res.boxes[-1, 2] > truth[0, 2] * 1.15  # it grew with the face


def test_appearance_rejects_bad_boxes_and_configs():
    frames, _ = video(2)
    with pytest.raises(BadImage, match="outside"):
        AppearanceModel(frames[0], (500, 500, 10, 10))
    with pytest.raises(BadImage, match="2x2"):
        AppearanceModel(frames[0], (5, 5, 1, 10))
    with pytest.raises(BadImage, match="colour"):
        AppearanceModel(frames[0][..., 0], (5, 5, 10, 10))
    with pytest.raises(ValueError, match="bits"):
        AppearanceConfig(bits=9)
    with pytest.raises(ValueError, match="scales"):
        AppearanceConfig(scales=())
    with pytest.raises(ValueError, match="rescale_scales"):
        AppearanceConfig(rescale_scales=(0.9, 1.1))
    with pytest.raises(ValueError, match="rescale_every"):
        AppearanceConfig(rescale_every=-1)
    with pytest.raises(ValueError, match="anchor_rate"):
        AppearanceConfig(anchor_rate=1.5)
    with pytest.raises(ValueError, match="anchor_scales"):
        AppearanceConfig(anchor_scales=(0.9, 1.1))
    with pytest.raises(ValueError, match="anchor_margin"):
        AppearanceConfig(anchor_margin=-0.1)


class ScriptedDetector:
    """A face detector stand-in: the first call (the first frame) prefers ``first``, every later
    one ``later`` (indices into ``rescale_scales``), with the best score ``best``."""

    threshold = 0.0

    def __init__(self, first, later, best):
        self.first, self.later, self.best, self.calls = first, later, best, []

    def score(self, crops):
        self.calls.append([c.shape for c in crops])
        out = np.full(len(crops), -1.0)
        out[self.first if len(self.calls) == 1 else self.later] = self.best
        return out


@pytest.mark.parametrize("best, grows", [(1.0, True), (-0.5, False)])
def test_detector_resizes_the_box_every_few_frames_only_when_it_is_confident(best, grows):
    frames, truth = video(8)
    # rescale every 3 frames, a quarter of the way, scales 0.8 .. 1.25 (the default scales)
    cfg = AppearanceConfig(rescale_every=3, rescale_margin=0.0, rescale_rate=0.25)
    plain = AppearanceModel(frames[0], truth[0], cfg)
    det = ScriptedDetector(first=2, later=4, best=best)  # learnt scale 1.0; later: 1.25 times the box
    sized = AppearanceModel(frames[0], truth[0], cfg, detector=det)
    x, y, w, _ = truth[0]
    a = b = (x + w / 2, y + truth[0][3] / 2, w)
    for k, f in enumerate(frames[1:4], start=1):
        pa, pb = plain.locate(f, *a), sized.locate(f, *b)
        a, b = pa[:3], pb[:3]
        if k < 3:  # no check yet: the two models agree
            assert pb == pytest.approx(pa)
    # frame 3 (the third located): the check moves the width 0.25 of the way to 1.25 times
    ratio = b[2] / a[2]
    assert ratio == pytest.approx(1 + 0.25 * 0.25) if grows else ratio == pytest.approx(1.0)
    assert len(det.calls) == 2 and det.calls[0] == [(48, 48)] * 5  # first frame + frame 3


def test_detector_learns_its_framing_on_the_first_frame():
    frames, truth = video(2)
    det = ScriptedDetector(first=1, later=2, best=1.0)  # the first box scores best at 0.9 times
    m = AppearanceModel(frames[0], truth[0], detector=det)
    assert m._face_scale == pytest.approx(0.9)
    unsure = AppearanceModel(frames[0], truth[0], detector=ScriptedDetector(1, 2, best=-1.0))
    assert unsure._face_scale == 1.0  # not a face to the detector: its framing is not learnt
    off = AppearanceModel(frames[0], truth[0], AppearanceConfig(rescale_every=0), detector=det)
    assert off.detector is None


def test_first_template_pulls_a_shrunk_box_back_only_when_the_target_looks_as_it_did():
    frames, truth = video(2)
    x, y, w, h = truth[0]
    # no other size cue and no updates: the anchor is the only difference between the two models
    plain_cfg = AppearanceConfig(seg_rate=0.0, template_rate=0.0, colour_rate=0.0)
    anchored_cfg = AppearanceConfig(seg_rate=0.0, template_rate=0.0, colour_rate=0.0, anchor_rate=0.5,
                                    anchor_ncc=0.8)
    plain, anchored = AppearanceModel(frames[0], truth[0], plain_cfg), AppearanceModel(frames[0], truth[0], anchored_cfg)
    centre, shrunk = (x + w / 2, y + h / 2), 0.8 * w  # a box that shrank onto part of the head
    a, b = plain.locate(frames[1], *centre, shrunk), anchored.locate(frames[1], *centre, shrunk)
    assert anchored.last_anchor_ncc >= 0.8
    grown = [1 + 0.5 * (s - 1) for s in anchored_cfg.anchor_scales if s > 1]
    assert b[2] / a[2] == pytest.approx(min(grown, key=lambda g: abs(g - b[2] / a[2]))) and b[2] > a[2]
    # a frame without the target (noise): the first template does not match, nothing changes
    noise = np.random.default_rng(1).integers(60, 110, frames[1].shape).astype(np.uint8)
    a, b = plain.locate(noise, *centre, shrunk), anchored.locate(noise, *centre, shrunk)
    assert anchored.last_anchor_ncc < 0.8 and b == pytest.approx(a)


def write_otb(root, frames, truth, sep=","):
    (root / "img").mkdir(parents=True)
    for k, f in enumerate(frames):
        cv2.imwrite(str(root / "img" / f"{k + 1:04d}.jpg"), f, [cv2.IMWRITE_JPEG_QUALITY, 95])
    (root / "groundtruth_rect.txt").write_text("\n".join(sep.join(f"{v:.1f}" for v in b) for b in truth) + "\n")


def test_track_cli_on_an_otb_folder(tmp_path, capsys):
    frames, truth = video(30)
    write_otb(tmp_path / "Seq", frames, truth, sep="\t")
    assert main(["faces", "track", str(tmp_path / "Seq"), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert set(r) >= {"success_rate", "success_auc", "precision_20px", "fps", "n_frames"}
    assert r["n_frames"] == 30 and r["success_rate"] >= 0.9 and r["grey"] is False
    assert main(["faces", "track", str(tmp_path / "Seq"), "--method", "opencv-camshift", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["method"] == "opencv-camshift"


def test_track_cli_bad_folders_exit_2(tmp_path, capsys):
    def fails(*argv, match):
        assert main(["faces", "track", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert match in err and "\n" not in err

    fails(str(tmp_path / "none"), match="does not exist")
    (tmp_path / "empty").mkdir()
    fails(str(tmp_path / "empty"), match="no img/ folder")
    frames, truth = video(3)
    write_otb(tmp_path / "bad", frames, truth)
    (tmp_path / "bad" / "groundtruth_rect.txt").write_text("1,2,3\n")
    fails(str(tmp_path / "bad"), match="expected 'x y w h'")
    (tmp_path / "bad" / "groundtruth_rect.txt").write_text("1,2,0,4\n")
    fails(str(tmp_path / "bad"), match="positive size")
    fails(match="either an OTB folder")
    grey, gtruth = video(3, grey=True)
    write_otb(tmp_path / "grey", grey, gtruth)
    fails(str(tmp_path / "grey"), "--method", "camshift", match="needs colour")


def blob_video(n=14):
    """A skin blob that moves right, vanishes for 3 frames and comes back 1.8 times larger
    beyond CamShift's reach: (frames, truth)."""
    frames, truth = [], []
    for k in range(n):
        img = np.full((120, 160, 3), 90, np.uint8)
        cx, a = (40 + 2 * k, 10) if k < 5 else (80, 18)
        if not 5 <= k < 8:
            cv2.ellipse(img, (cx, 60), (a, int(1.25 * a)), 0, 0, 360, SKIN_BGR, -1)
        frames.append(img)
        truth.append((cx - a, 60 - 1.25 * a, 2 * a, 2.5 * a))
    return frames, np.asarray(truth, float)


def test_report_method_drops_a_lost_members_motion_and_pipeline_coasts():
    """``"report"`` runs ``PipelineConfig.report()``'s Multi-CAMSHIFT (step 4: a lost
    member's velocity is wrong information, it waits where it was last tracked);
    ``"pipeline"`` the node's default (it coasts on its velocity). Both find the blob again."""
    frames, truth = blob_video()
    skin = SkinModel()
    report = track_sequence(frames, truth[0], skin, "report").boxes
    pipeline = track_sequence(frames, truth[0], skin, "pipeline").boxes
    for boxes in (report, pipeline):
        assert otb_scores(boxes[:5], truth[:5])["success_rate"] == 1.0  # tracked before the gap
        assert otb_scores(boxes[-3:], truth[-3:])["success_rate"] == 1.0  # found again
    assert np.all(report[5:8] == report[4])  # the gap: stays put
    assert np.all(np.diff(pipeline[4:8, 0]) > 0)  # the gap: coasts right
    with pytest.raises(ValueError, match="skin model"):
        track_sequence(frames, truth[0], None, "report")
