import numpy as np
import pytest

from ntuhr_faces.classifiers import UNKNOWN
from ntuhr_faces.errors import BadImage, TrainingError
from ntuhr_faces.face_model import FaceModel
from ntuhr_faces.pipeline import FacePipeline, PipelineConfig, annotate
from ntuhr_faces.synthetic import paste_face, render_blobs, synthetic_face

pytestmark = pytest.mark.unit


def test_tracking_only_reports_every_blob_with_unknown_identity():
    rng = np.random.default_rng(0)
    pipe = FacePipeline(None)
    for t in range(5):
        faces = pipe.process(render_blobs((240, 320), [(80 + t, 100), (220, 140 - t)], rng))
    assert len(faces) == 2
    assert {f.identity for f in faces} == {UNKNOWN} and {f.view for f in faces} == {UNKNOWN}
    xs = sorted(f.box[0] + f.box[2] / 2 for f in faces)
    assert abs(xs[0] - 84) < 6 and abs(xs[1] - 220) < 6
    assert pipe.tracking_only


def test_faces_are_recognised_and_plain_skin_is_not_a_face(small_model, tmp_path):
    rng = np.random.default_rng(1)
    model = FaceModel.load(small_model.save(tmp_path / "m.model"))
    from ntuhr_faces.datasets import jitter

    for name, k in (("alice", 3), ("bob", 11)):  # enrolled from loosely framed crops
        crops = [c for _ in range(4) for c in jitter(synthetic_face(k, rng), rng, 2, 0.75)]
        model.enrol(name, crops, rng)
    pipe = FacePipeline(model, PipelineConfig(classify_every=1))
    for _ in range(6):
        frame = render_blobs((160, 240), [(200, 120)], rng, axes=(14, 18))  # a "hand"
        paste_face(frame, synthetic_face(3, rng, size=(46, 56)), 30, 40)
        faces = pipe.process(frame)
    assert len(pipe.last_tracks) == 2
    assert len(faces) == 1
    f = faces[0]
    assert f.identity == "alice" and f.confidence > 0.5
    assert 30 - 6 <= f.box[0] <= 30 + 12 and f.box[0] + f.box[2] <= 76 + 6


def test_annotate_draws_on_a_copy():
    rng = np.random.default_rng(2)
    img = render_blobs((60, 80), [(40, 30)], rng)
    pipe = FacePipeline(None)
    faces = pipe.process(img)
    out = annotate(img, faces)
    assert out.shape == img.shape and not np.array_equal(out, img)


def test_bad_inputs():
    pipe = FacePipeline(None)
    with pytest.raises(BadImage, match="colour"):
        pipe.process(np.zeros((10, 10), np.uint8))
    with pytest.raises(ValueError, match="classify_every"):
        PipelineConfig(classify_every=0)


def test_skin_adaptation_moves_towards_the_camera_but_stays_bounded():
    from ntuhr_faces.skin import SkinModel

    rng = np.random.default_rng(3)
    pipe = FacePipeline(None, PipelineConfig(adapt_skin=0.5, adapt_max_distance=2.0))
    base = pipe.base_skin
    shifted = cv2_skin(rng, base, dcr=-6)
    pipe._adapt_skin(shifted)
    assert pipe.skin.mean_cbcr[1] < base.mean_cbcr[1]  # moved towards the samples
    assert base.mahalanobis(pipe.skin.mean_cbcr) <= 2.0
    far = cv2_skin(rng, base, dcr=-60)  # not skin as we know it: ignored
    before = pipe.skin
    pipe._adapt_skin(far)
    assert pipe.skin is before
    assert isinstance(before, SkinModel)


def cv2_skin(rng, model, dcr):
    import cv2

    cb, cr = model.mean_cbcr
    ycc = np.stack([rng.integers(120, 180, 400), np.full(400, cr + dcr), np.full(400, cb)], 1)
    ycc = np.clip(ycc + rng.normal(0, 1.5, ycc.shape), 0, 255).astype(np.uint8).reshape(-1, 1, 3)
    return cv2.cvtColor(ycc, cv2.COLOR_YCrCb2BGR).reshape(-1, 3)


def test_background_model_suppresses_a_static_skin_coloured_region():
    import cv2

    from ntuhr_faces.background import BackgroundModel
    from ntuhr_faces.synthetic import skin_bgr

    rng = np.random.default_rng(4)

    def scene(face_x=None):
        frame = render_blobs((240, 320), [] if face_x is None else [(face_x, 100)], rng)
        cv2.rectangle(frame, (230, 60), (290, 180), skin_bgr(), -1)  # a wooden door: static
        return frame

    with_bg = FacePipeline(None, background=BackgroundModel.from_frames([scene() for _ in range(5)]))
    without = FacePipeline(None)
    for t in range(6):
        frame = scene(60 + 3 * t)
        a = with_bg.process(frame)
        b = without.process(frame)
    assert len(b) == 2  # skin alone: the door is a "face" too
    assert len(a) == 1 and abs(a[0].box[0] + a[0].box[2] / 2 - 75) < 8


def test_live_enrolment_collects_crops_of_the_confirmed_face(small_model, tmp_path):
    rng = np.random.default_rng(6)
    model = FaceModel.load(small_model.save(tmp_path / "m.model"))
    pipe = FacePipeline(model, PipelineConfig(classify_every=1), rng=rng)
    with pytest.raises(TrainingError, match="not allowed"):
        pipe.start_enrolment("unknown")
    pipe.start_enrolment("dave", n_crops=3)
    for _ in range(10):
        frame = render_blobs((160, 240), [], rng)
        pipe.process(paste_face(frame, synthetic_face(5, rng), 60, 50))
        if pipe.last_enrolled:
            break
    assert pipe.last_enrolled is not None and pipe.last_enrolled[:2] == ("dave", 3)
    assert pipe.enrolment is None and model.identities.names == ["dave"]
    with pytest.raises(TrainingError, match="tracking-only"):
        FacePipeline(None).start_enrolment("eve")


def test_a_person_is_named_in_one_place_at_a_time() -> None:
    from ntuhr_common.types import FaceObservation
    from ntuhr_faces.pipeline import _one_place_per_person

    faces = [FaceObservation(1, (10, 10, 20, 20), "alice", 0.9), FaceObservation(2, (200, 150, 30, 30), "alice", 0.4),
             FaceObservation(3, (100, 10, 20, 20), "bob", 0.5), FaceObservation(4, (50, 50, 20, 20), "unknown", 0.1)]
    out = _one_place_per_person(faces)
    assert [f.identity for f in out] == ["alice", "unknown", "bob", "unknown"]
    assert out[1].extra["name_taken_by"] == 1 and out[1].box == faces[1].box


def test_report_preset_selects_the_reports_methods():
    from ntuhr_faces.pipeline import PipelineConfig

    r = PipelineConfig.report()
    assert r.tracker.divergence == "report" and not r.head_refine and r.adapt_skin == 0.0
    assert PipelineConfig().tracker.divergence == "keep"
    assert PipelineConfig.report(classify_every=1).classify_every == 1


def test_appearance_refine_keeps_a_track_on_a_face_beside_a_skin_coloured_hand():
    """Tracking-only, with and without a track's own appearance, on generated video: a
    textured face moving right and growing past a skin-coloured hand that stays put."""
    from ntuhr_faces.camshift import iou
    from ntuhr_faces.pipeline import FacePipeline, PipelineConfig
    from ntuhr_faces.synthetic import face_video

    frames, truth = face_video(40)
    pipe = FacePipeline(None, PipelineConfig(appearance_refine=True))
    hits = 0
    for f, b in zip(frames, truth, strict=True):
        pipe.process(f)
        hits += any(iou(t.box, tuple(b)) > 0.5 for t in pipe.last_tracks)
    assert hits >= 0.9 * len(frames)
    assert any(pipe.tracker.has_appearance(t.track_id) for t in pipe.last_tracks)
