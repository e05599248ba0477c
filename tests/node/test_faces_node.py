"""Face node in-process: generated frames in, /faces (the MarkerArray contract), /faces/image
and /diagnostics out; bad input is reported and the node keeps serving."""

from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image
from visualization_msgs.msg import MarkerArray

from ntuhr_bringup.conversions import array_to_image, image_to_array, markers_to_faces
from ntuhr_bringup.runtime import QOS_DEFAULT, QOS_SENSOR
from ntuhr_faces.datasets import jitter
from ntuhr_faces.faces_node import FacesNode
from ntuhr_faces.synthetic import paste_face, render_blobs, synthetic_face, synthetic_model
from tests.helpers import NodeHarness, harness_factory, parameter_overrides, spin_until

pytestmark = pytest.mark.node

FRAME = "left_camera_optical_frame"


class Harness(NodeHarness):
    def __init__(self, ctx, **params) -> None:
        super().__init__(ctx, FacesNode(context=ctx, parameter_overrides=parameter_overrides(params)), "faces_test_io")
        self.faces: list[MarkerArray] = []
        self.images: list[Image] = []
        self.diag: list[DiagnosticStatus] = []
        self.io.create_subscription(MarkerArray, "/faces", self.faces.append, QOS_DEFAULT)
        self.io.create_subscription(Image, "/faces/image", self.images.append, QOS_SENSOR)
        self.io.create_subscription(
            DiagnosticArray, "/diagnostics",
            lambda m: self.diag.extend(s for s in m.status if s.name == "faces"), QOS_DEFAULT,
        )
        self.pub = self.io.create_publisher(Image, "/stereo/left/image_raw", QOS_SENSOR)
        spin_until(self.ex, lambda: self.pub.get_subscription_count() > 0, 10.0, "discovery")

    def send(self, arr, encoding="bgr8") -> None:
        stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(array_to_image(arr, encoding, stamp=stamp, frame_id=FRAME))



def show_face(h: Harness, k: int, rng, frames: int = 8):
    """Show synthetic person ``k`` for ``frames`` frames; the faces of the last /faces."""
    got = []
    for _ in range(frames):
        frame = render_blobs((160, 240), [], rng)
        paste_face(frame, synthetic_face(k, rng), 60, 50)
        n = len(h.faces)
        h.send(frame)
        spin_until(h.ex, lambda n=n: len(h.faces) > n, 10.0, "/faces")
        got = markers_to_faces(h.faces[-1])
    return got


@pytest.fixture
def harness(ros_context):
    yield from harness_factory(Harness, ros_context)


def test_tracking_only_publishes_the_faces_contract(harness):
    h = harness(model_path="none")
    rng = np.random.default_rng(0)
    centres = [(80, 100), (230, 150)]
    for _k in range(6):
        h.send(render_blobs((240, 320), centres, rng))
        n = len(h.faces)
        spin_until(h.ex, lambda n=n: len(h.faces) > n, 10.0, "/faces")
    faces = markers_to_faces(h.faces[-1])
    assert len(faces) == 2
    got = sorted((f.box[0] + f.box[2] / 2, f.box[1] + f.box[3] / 2) for f in faces)
    for (gx, gy), (tx, ty) in zip(got, sorted(centres), strict=True):
        assert abs(gx - tx) < 6 and abs(gy - ty) < 6
    assert {f.identity for f in faces} == {"unknown"}
    assert h.faces[-1].markers[1].header.frame_id == FRAME
    assert len({f.track_id for f in faces}) == 2
    spin_until(h.ex, lambda: len(h.images) > 0, 10.0, "/faces/image")
    img = image_to_array(h.images[-1])
    assert img.shape == (240, 320, 3)
    spin_until(h.ex, lambda: any(s.level == DiagnosticStatus.WARN and "tracking-only" in s.message for s in h.diag),
               10.0, "tracking-only status")


def test_bad_input_is_reported_and_the_node_keeps_serving(harness):
    h = harness(model_path="none", publish_image=False)
    h.send(np.zeros((20, 30), np.uint8), encoding="mono8")
    spin_until(h.ex, lambda: any(s.level == DiagnosticStatus.ERROR and "not supported" in s.message for s in h.diag),
               10.0, "error status for mono8")
    empty = Image(encoding="bgr8", width=0, height=0, step=0)
    empty.header.frame_id = FRAME
    h.pub.publish(empty)
    spin_until(h.ex, lambda: any("empty" in s.message for s in h.diag), 10.0, "error status for an empty image")
    assert h.node.diag.counter("bad_frames") == 2
    rng = np.random.default_rng(1)
    h.send(render_blobs((120, 160), [(80, 60)], rng))
    spin_until(h.ex, lambda: len(h.faces) > 0, 10.0, "/faces after bad input")
    assert len(markers_to_faces(h.faces[-1])) == 1


def test_recognises_an_enrolled_person(harness, tmp_path):
    rng = np.random.default_rng(2)
    model = synthetic_model(np.random.default_rng(7))
    for name, k in (("alice", 3), ("bob", 11)):
        model.enrol(name, [c for _ in range(4) for c in jitter(synthetic_face(k, rng), rng, 2, 0.75)], rng)
    path = model.save(tmp_path / "m.model")
    h = harness(model_path=str(path), classify_every=1)
    assert h.node.wait_for_model(30.0)
    # the node's identity stage names people with the cross-validated closed-set SVM
    ident = h.node._pipeline.model.identities.identifier
    assert ident is not None and sorted(ident.names) == ["alice", "bob"]
    got = show_face(h, 3, rng)
    assert len(got) == 1 and got[0].identity == "alice"
    assert got[0].view in ("straight", "left", "right", "up")
    spin_until(h.ex, lambda: any(s.level == DiagnosticStatus.OK for s in h.diag), 10.0, "ok status")


def test_rejects_bad_parameters(ros_context):
    from rclpy.exceptions import InvalidParameterValueException

    with pytest.raises(InvalidParameterValueException, match="out of range"):
        FacesNode(context=ros_context, parameter_overrides=[Parameter("max_faces", value=0)])
    node = FacesNode(context=ros_context, parameter_overrides=[Parameter("model_path", value="none")])
    try:
        assert not node.set_parameters([Parameter("min_density", value=5.0)])[0].successful
        # inside the descriptor ranges but inconsistent: rejected by the pipeline config
        assert not node.set_parameters([Parameter("confirm_votes", value=50)])[0].successful
        assert node.set_parameters([Parameter("max_faces", value=3)])[0].successful
        assert node._pipeline.config.tracker.max_members == 3
    finally:
        node.destroy_node()


def test_live_enrolment_from_the_camera(harness, tmp_path):
    rng = np.random.default_rng(5)
    model = synthetic_model(np.random.default_rng(7))
    model.enrol("bob", [c for _ in range(4) for c in jitter(synthetic_face(11, rng), rng, 2, 0.75)], rng)
    path = model.save(tmp_path / "m.model")
    h = harness(model_path=str(path), classify_every=1, enrol_crops=4)
    assert h.node.wait_for_model(30.0)

    def frame():
        f = render_blobs((160, 240), [], rng)
        return paste_face(f, synthetic_face(3, rng), 60, 50)

    for _ in range(3):  # the face gets confirmed first
        n = len(h.faces)
        h.send(frame())
        spin_until(h.ex, lambda n=n: len(h.faces) > n, 10.0, "/faces")
    assert h.node.set_parameters([Parameter("enrol_name", value="carol")])[0].successful
    for _ in range(12):
        n = len(h.faces)
        h.send(frame())
        spin_until(h.ex, lambda n=n: len(h.faces) > n, 10.0, "/faces")
    spin_until(h.ex, lambda: any("enrolled 'carol'" in s.message for s in h.diag), 10.0, "enrolment status")
    from ntuhr_faces.face_model import read_header

    assert "carol" in read_header(path)["identities"]
    assert markers_to_faces(h.faces[-1])[0].identity == "carol"


def _photos(folder, identity: int, n: int, rng) -> None:
    """Colour photos of one synthetic person (the face pasted at random places)."""
    import cv2

    folder.mkdir(parents=True)
    for k in range(n):
        img = render_blobs((120, 160), [], rng)
        paste_face(img, synthetic_face(identity, rng), int(rng.integers(10, 100)), int(rng.integers(8, 56)))
        cv2.imwrite(str(folder / f"{k:02d}.png"), img)


def test_a_gallery_is_enrolled_at_start_and_named_on_faces(harness, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))  # the child process writes it
    rng = np.random.default_rng(8)
    _photos(tmp_path / "people" / "alice", 3, 6, rng)
    _photos(tmp_path / "people" / "bob", 11, 6, rng)
    base = synthetic_model(np.random.default_rng(7)).save(tmp_path / "m.model")
    h = harness(model_path=str(base), classify_every=1, gallery=[str(tmp_path / "people")])
    assert h.node.wait_for_model(120.0)
    assert sorted(h.node._pipeline.model.identities.names) == ["alice", "bob"]
    cached = list((tmp_path / "cache" / "ntuhr" / "faces").glob("gallery-*.model"))
    assert len(cached) == 1
    from ntuhr_faces.face_model import read_header

    assert read_header(base)["identities"] == []  # the model file itself is left as it was
    got = show_face(h, 3, rng)
    assert [f.identity for f in got] == ["alice"]
    spin_until(h.ex, lambda: any(s.level == DiagnosticStatus.OK and "gallery: alice (6 of 6 photos)" in s.message
                                 for s in h.diag), 10.0, "the gallery in the status")
    # a second start loads the cached enrolment instead of enrolling again
    h2 = harness(model_path=str(base), gallery=[str(tmp_path / "people")])
    assert h2.node.wait_for_model(60.0) and h2.node._trainer is None
    assert sorted(h2.node._pipeline.model.identities.names) == ["alice", "bob"]


def test_a_gallery_of_absent_shared_data_is_skipped_and_said(harness, tmp_path, monkeypatch):
    monkeypatch.setenv("NTUHR_DATA", str(tmp_path / "no_data"))
    base = synthetic_model(np.random.default_rng(7)).save(tmp_path / "m.model")
    h = harness(model_path=str(base), gallery=["eve=data://faces/eve/*.jpg"])
    assert h.node.wait_for_model(60.0)
    assert h.node._pipeline.model.identities.names == [] and h.node._trainer is None
    spin_until(h.ex, lambda: any(s.level == DiagnosticStatus.OK and "gallery: nobody enrolled (no shared data)"
                                 in s.message for s in h.diag), 10.0, "the skipped gallery in the status")


def test_a_bad_gallery_is_reported_and_the_model_still_serves(harness, tmp_path):
    base = synthetic_model(np.random.default_rng(7)).save(tmp_path / "m.model")
    h = harness(model_path=str(base), gallery=[f"eve={tmp_path}/nothing_*.png"])
    assert h.node.wait_for_model(60.0)
    spin_until(h.ex, lambda: any("gallery not enrolled" in s.message and "names no image" in s.message
                                 for s in h.diag), 10.0, "the bad gallery in the status")


def test_the_rate_reached_is_on_diagnostics(harness):
    """Frames stamped 0.1 s apart, each tracked: the status carries ~10 Hz reached of ~10 Hz."""
    import time

    from builtin_interfaces.msg import Time

    h = harness(model_path="none")
    rng = np.random.default_rng(1)

    def send_at(k: int) -> None:
        n = len(h.faces)
        msg = array_to_image(render_blobs((120, 160), [(60, 60)], rng), "bgr8", frame_id=FRAME)
        msg.header.stamp = Time(sec=100 + k // 10, nanosec=(k % 10) * 100_000_000)
        h.pub.publish(msg)
        spin_until(h.ex, lambda: len(h.faces) > n, 10.0, "/faces")

    for k in range(12):
        send_at(k)
    deadline = time.monotonic() + 1.2  # the status is refreshed once a second
    while time.monotonic() < deadline:
        h.ex.spin_once(timeout_sec=0.05)
    send_at(12)

    def rates():
        for s in reversed(h.diag):
            v = {kv.key: kv.value for kv in s.values}
            if v.get("faces_rate_hz"):
                return float(v["faces_rate_hz"]), float(v["faces_expected_hz"]), s
        return None

    spin_until(h.ex, lambda: rates() is not None, 10.0, "a status with the rate reached")
    reached, expected, status = rates()
    assert reached == pytest.approx(10.0, rel=0.05) and expected == pytest.approx(10.0, rel=0.05)
    assert "cannot keep the rate" not in status.message


def test_the_report_config_runs_the_reports_face_pipeline(ros_context):
    """``ntuhr bringup --config report`` gives the faces node PipelineConfig.report()'s steps;
    the default config keeps ours; a bad divergence value is rejected with the reason."""
    from ntuhr_bringup.config_schema import load_config
    from ntuhr_faces.pipeline import PipelineConfig

    report, default = PipelineConfig.report(), PipelineConfig()
    for name, want in (("report", report), (None, default)):
        values = load_config(name).nodes["faces"].parameters
        overrides = parameter_overrides({**{k: v for k, v in values.items() if k != "use_sim_time"},
                                         "model_path": "none"})
        node = FacesNode(context=ros_context, parameter_overrides=overrides)
        try:
            got = node._pipeline.config
            assert got.tracker.divergence == want.tracker.divergence, name
            assert (got.head_refine, got.adapt_skin) == (want.head_refine, want.adapt_skin), name
            if name is None:
                bad = node.set_parameters([Parameter("divergence", value="forget")])[0]
                assert not bad.successful and "divergence 'forget'" in bad.reason
        finally:
            node.destroy_node()
    assert report.tracker.divergence == "report" != default.tracker.divergence


def test_the_report_config_loads_the_report_kind_model(ros_context, tmp_path, monkeypatch):
    """``ntuhr bringup --config report`` sets ``model_path: report``: the node loads the cached
    report-kind model (grey-pattern eigenfaces + SVM face / non-face, masked eigenface
    identity), not the default model cached beside it."""
    from ntuhr_bringup.config_schema import load_config
    from ntuhr_faces import face_model as fm
    from ntuhr_faces.classifiers import report_face_config, report_identity_config

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.delenv("NTUHR_FACES_MODEL", raising=False)
    synthetic_model(np.random.default_rng(7), n_train=30, kind="report").save(fm.default_model_path("report"))
    synthetic_model(np.random.default_rng(7), n_train=30).save(fm.default_model_path())
    values = load_config("report").nodes["faces"].parameters
    assert values["model_path"] == "report" and load_config().nodes["faces"].parameters["model_path"] == ""
    overrides = parameter_overrides({k: v for k, v in values.items() if k != "use_sim_time"})
    node = FacesNode(context=ros_context, parameter_overrides=overrides)
    try:
        assert node.wait_for_model(60.0)
        model = node._pipeline.model
        assert model.face.config == report_face_config()
        assert model.identities.config == report_identity_config()
        assert model.provenance["trained_on"]["kind"] == "report"
    finally:
        node.destroy_node()
