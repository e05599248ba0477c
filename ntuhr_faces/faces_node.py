"""Face node: a camera image in, ``/faces`` (and ``/faces/image``, ``/diagnostics``) out.

Subscribes ``image_topic`` (default the left head camera ``/stereo/left/image_raw``; rgb8
or bgr8) and runs :class:`ntuhr_faces.pipeline.FacePipeline` on every frame it can, in a
worker thread (the callback only hands the newest frame over; a frame replaced before the
worker took it counts as ``dropped_busy``, and a rate below the camera's is said on
``/diagnostics`` with the rate reached): skin
probability (optionally gated by a background model learnt from the first frames),
Multi-CAMSHIFT, the face-mask rule, and the model's face / pose / identity stages.

Publishes

* ``/faces`` ``visualization_msgs/MarkerArray`` via ``ntuhr_bringup.conversions.faces_to_markers``:
  one LINE_STRIP per face in pixel coordinates of the camera's optical frame, ns "faces",
  id = track id, text ``identity=<name>;view=<v>;confidence=<c>``;
* ``/faces/image`` ``sensor_msgs/Image`` bgr8, the frame with the faces drawn
  (``publish_image``);
* ``/diagnostics``: ok / warn (tracking-only, model loading) / error (bad input), with the
  counters ``frames``, ``bad_frames``, ``faces`` and the mean processing time.

The model: ``model_path`` empty loads the cached default model, training it from
``$NTUHR_DATA/faces`` on first use (in a child process: the node tracks, tracking-only,
meanwhile); ``"report"`` loads (or trains) the cached report-kind model, the report's
eigenface stages (:func:`ntuhr_faces.face_model.train_from_data`, ``ntuhr bringup --config
report``); ``"none"`` runs tracking-only on the generic skin prior. ``gallery`` names people
to know from the start (photos, see :mod:`ntuhr_faces.gallery`): they are enrolled into the
model in a child process (``ntuhr faces gallery``) whose result is cached beside the default
model, so later starts load it; a stop of the node ends the child. Bad input (an
unsupported encoding, an empty image) is logged and reported; the node keeps running.
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import Image
from visualization_msgs.msg import MarkerArray

from ntuhr_bringup.conversions import (
    ImageConversionError,
    array_to_image,
    faces_to_markers,
    image_to_array,
    stamp_to_ns,
)
from ntuhr_bringup.rate import RateCheck
from ntuhr_bringup.runtime import (
    QOS_DEFAULT,
    QOS_SENSOR,
    Diagnostics,
    LatestWorker,
    config_from_parameters,
    declare_parameters,
    float_range,
    int_range,
    run_node,
)
from ntuhr_bringup.validate import InputGuard, check_image
from ntuhr_faces.background import BackgroundConfig, BackgroundModel
from ntuhr_faces.camshift import MultiCamShiftConfig
from ntuhr_faces.errors import BadImage, FacesError
from ntuhr_faces.pipeline import FacePipeline, PipelineConfig, annotate

# name -> (default, description, descriptor extras)
PARAMETERS: dict[str, tuple[Any, str, dict]] = {
    "image_topic": ("/stereo/left/image_raw", "camera image to track faces in (rgb8 / bgr8)", {"read_only": True}),
    "model_path": ("", "face model file; '' = cached default (trained from $NTUHR_DATA on first use); "
                   "'report' = cached report-kind model (the report's eigenface stages, trained likewise); "
                   "'none' = tracking-only", {"read_only": True}),
    "optical_frame": ("", "frame_id of /faces; '' = the image's frame_id (else left_camera_optical_frame)", {}),
    "publish_image": (True, "publish the annotated frame on /faces/image", {}),
    "max_faces": (6, "most faces tracked at once", {"integer_range": int_range(1, 32)}),
    "pyramid_levels": (1, "coarse search level of Multi-CAMSHIFT (0 = full resolution only)",
                       {"integer_range": int_range(0, 3)}),
    "detect_threshold": (96, "skin probability (0..255) that seeds a new face track",
                         {"integer_range": int_range(1, 255)}),
    "min_blob_area_px": (60, "smallest skin region accepted as a new face [px]",
                         {"integer_range": int_range(1, 100000)}),
    "min_density": (0.10, "mean probability / 255 below which a track is lost",
                    {"floating_point_range": float_range(0.0, 0.99)}),
    "max_missed_frames": (8, "frames a lost track coasts before it is removed", {"integer_range": int_range(0, 1000)}),
    "divergence": ("keep", "Multi-CAMSHIFT step 4 for a lost track: 'keep' (it coasts on its velocity and size) "
                   "or 'report' (the report: its position, size and velocity are discarded)", {}),
    "classify_every": (3, "run face / pose / identity on a track every N frames", {"integer_range": int_range(1, 1000)}),
    "vote_frames": (7, "answers per track voted over for identity and view", {"integer_range": int_range(1, 1000)}),
    "head_refine": (False, "refine tracks with the elliptical head model (keeps heads that turn away; "
                    "about 5-7 ms per face at 320x240)", {}),
    "face_threshold": (-0.25, "face / non-face decision value above which a crop counts as a face",
                       {"floating_point_range": float_range(-5.0, 5.0)}),
    "confirm_votes": (2, "face answers that confirm a track as a face", {"integer_range": int_range(1, 1000)}),
    "adapt_skin": (0.1, "weight of confirmed faces' skin colour merged into the skin model every 10 frames "
                   "(0 = fixed skin model)", {"floating_point_range": float_range(0.0, 1.0)}),
    "identity_margin": (0.3, "best identity must beat the runner-up by this SVM margin, else 'unknown'",
                        {"floating_point_range": float_range(0.0, 10.0)}),
    "gallery": ([""], "people enrolled at start from photos: entries 'DIR' (DIR/<name>/<photos>) or "
                "'name=PATH' (a folder, a file or a pattern with * ? [] {0001..0020}); data://... lies in "
                "$NTUHR_DATA and is skipped when absent; [''] = nobody", {"read_only": True}),
    "enrol_name": ("", "set to a name to enrol the nearest confirmed face from the next enrol_crops crops "
                   "(its SVMs only); the model file is then saved", {}),
    "enrol_crops": (8, "face crops collected for an enrolment", {"integer_range": int_range(1, 200)}),
    "background_frames": (0, "learn a background model from the first N frames (0 = off; else at least "
                          f"{BackgroundConfig.min_frames})",
                          {"integer_range": int_range(0, 1000), "read_only": True}),
    "background_alpha": (0.02, "background update rate per frame", {"floating_point_range": float_range(0.0, 1.0)}),
    "max_image_pixels": (4_000_000, "largest image accepted [px]; larger ones are refused",
                         {"integer_range": int_range(1, 100_000_000)}),
}


def pipeline_config_from(v: dict[str, Any]) -> PipelineConfig:
    """The pipeline config of a parameter dict (raises ValueError with the reason)."""
    n_bg = int(v["background_frames"])
    if 0 < n_bg < BackgroundConfig.min_frames:
        raise ValueError(f"background_frames {n_bg}: 0 (off) or at least {BackgroundConfig.min_frames} "
                         "(the background median needs them)")
    tracker = config_from_parameters(
        MultiCamShiftConfig, v, ("pyramid_levels", "detect_threshold", "min_blob_area_px", "min_density",
                                 "max_missed_frames", "divergence"), renamed={"max_members": "max_faces"})
    return config_from_parameters(
        PipelineConfig, v, ("classify_every", "vote_frames", "head_refine", "face_threshold", "confirm_votes",
                            "adapt_skin"), tracker=tracker)


class FacesNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("ntuhr_faces", **kwargs)
        self._values = declare_parameters(self, PARAMETERS)
        config = pipeline_config_from(self._values)  # bad parameters: the node refuses to start
        self.diag = Diagnostics(self, "faces")
        self.guard = InputGuard(self, self.diag, level="error", throttle_s=5.0)
        self._lock = threading.Lock()
        self._pipeline = FacePipeline(None, config)
        self._bg_frames: list[np.ndarray] = []
        self._times: list[float] = []
        self._mode = "tracking-only"
        self._status_t = -1e9
        self.pub_faces = self.create_publisher(MarkerArray, "/faces", QOS_DEFAULT)
        self.pub_image = self.create_publisher(Image, "/faces/image", QOS_SENSOR)
        self.sub = self.create_subscription(
            Image, str(self._values["image_topic"]),
            self.guard.guarded(str(self._values["image_topic"]), self._on_image, counter="bad_frames"), QOS_SENSOR,
            callback_group=MutuallyExclusiveCallbackGroup(),
        )
        self.add_on_set_parameters_callback(self._on_parameters)
        self._loader: threading.Thread | None = None
        self._closing = threading.Event()
        self.rate = RateCheck("faces")  # frames tracked vs frames arriving, per second of their stamps
        self._worker: LatestWorker[tuple[Image, np.ndarray]] = LatestWorker(
            lambda job: self._process(*job), name="faces-worker", on_error=self._internal_error)
        self._trainer = None
        self._gallery_note = ""  # what became of the gallery, for the ready status
        path = str(self._values["model_path"])
        if path.lower() == "none":
            self.diag.warn("tracking-only (model_path is 'none'): identities and views are 'unknown'")
            if any(self._values["gallery"]):
                self.get_logger().warn("gallery not enrolled: model_path is 'none' (tracking-only)")
        else:
            self.diag.warn("loading the face model; tracking-only until it is ready")
            self._loader = threading.Thread(target=self._load_model, args=(path,), daemon=True)
            self._loader.start()

    # -- model --------------------------------------------------------------------------
    def _load_model(self, path: str) -> None:
        from ntuhr_faces.face_model import FaceModel, default_model, default_model_path

        kind = "report" if path.lower() == "report" else "default"
        if kind == "report":
            path = ""  # the cached model of that kind
        try:
            if not path and not default_model_path(kind).is_file() and not self._train_default_model(kind):
                return
            base = Path(path) if path else default_model_path(kind)
            gallery = self._gallery()
            model = self._gallery_model(base, gallery) if gallery is not None and base.is_file() else None
            if self._closing.is_set():
                return
            if model is None:
                model = FaceModel.load(path) if path else default_model(np.random.default_rng(0),
                                                                        log=self.get_logger().info, kind=kind)
        except (FacesError, OSError) as exc:
            self.get_logger().warn(f"face model unavailable: {exc}")
            self.diag.warn(f"tracking-only: {exc}")
            return
        if model.identities is not None:
            model.identities.margin = float(self._values["identity_margin"])
        with self._lock:
            # a fresh tracker: the tracking-only members (any skin blob) would otherwise keep
            # their slots, and a face first seen meanwhile could never get one
            old = self._pipeline
            self._pipeline = FacePipeline(model, old.config, background=old.background)
            self._mode = "recognising"
        who = ", ".join(model.identities.names) if model.identities is not None else ""
        self.get_logger().info(f"face model ready (views {list(model.views)}; enrolled: {who or 'nobody'})")
        note = f"; {self._gallery_note}" if self._gallery_note else ""
        self.diag.ok(f"face model ready{note}", enrolled=len(model.identities.names) if model.identities else 0)

    def _gallery(self):
        """The parsed ``gallery`` parameter (None: empty, absent data or bad, each said once)."""
        from ntuhr_bringup.datapath import data_dir
        from ntuhr_faces.gallery import parse_gallery

        entries = [e for e in self._values["gallery"] if e]
        if not entries:
            return None
        try:
            gallery = parse_gallery(entries)
        except FacesError as exc:
            self._gallery_note = f"gallery not enrolled: {exc}"
            self.get_logger().warn(self._gallery_note)
            return None
        if gallery.absent:
            what = "nobody enrolled" if not gallery.people else f"enrolling only {', '.join(gallery.names)}"
            n = len(gallery.absent)
            where = (f"the shared data are not at {data_dir()}; set NTUHR_DATA" if not data_dir().is_dir()
                     else f"e.g. {gallery.absent[0]!r}")
            self.get_logger().warn(f"gallery: {what}: {n} data:// {'entry finds' if n == 1 else 'entries find'} "
                                   f"no photos ({where})")
            self._gallery_note = f"gallery: {what} (no shared data)"
        return gallery if gallery.people else None

    def _gallery_model(self, base: Path, gallery):
        """The base model with the gallery enrolled: from the cache, else enrolled in a child
        process (``ntuhr faces gallery``) that writes the cache. None if that failed."""
        from ntuhr_faces.face_model import FaceModel
        from ntuhr_faces.gallery import cached_model_path, prune_cache

        cache = cached_model_path(base, gallery)
        cached = cache.is_file()
        if not cached:
            self.get_logger().info(f"enrolling the gallery ({', '.join(gallery.names)}) from their photos")
            entries = [e for e in self._values["gallery"] if e]
            args = ["faces", "gallery", "--model", str(base), "--out", str(cache), "--", *entries]
            if not self._run_child(args, "enrolling the gallery"):
                self._gallery_note = "gallery not enrolled (see the log)"
                return None
            prune_cache()
        try:
            model = FaceModel.load(cache)
        except FacesError as exc:
            self._gallery_note = f"gallery not enrolled: {exc}"
            self.get_logger().warn(self._gallery_note)
            return None
        report = model.provenance.get("gallery", {})
        used, rejected = report.get("used", {}), report.get("rejected", {})
        people = ", ".join(f"{n} ({len(used.get(n, []))} of {len(used.get(n, [])) + len(rejected.get(n, []))} photos)"
                           for n in sorted(set(used) | set(rejected)))
        self._gallery_note = f"gallery: {people or 'nobody'}"
        self.get_logger().info(f"gallery enrolled: {people or 'nobody'}" + (" (cached)" if cached else ""))
        return model

    def _train_default_model(self, kind: str = "default") -> bool:
        """Train the cached model of ``kind`` in a child process (``ntuhr faces train``), so
        that a node stopped meanwhile ends the training instead of dying inside it. True when
        it worked."""
        from ntuhr_bringup.datapath import data_dir
        from ntuhr_faces.face_model import default_model_path

        if not (data_dir() / "faces").is_dir():
            return True  # default_model() says what is missing
        self.get_logger().info(f"no face model at {default_model_path(kind)}: training it from the shared data")
        return self._run_child(["faces", "train", "--kind", kind], f"training the {kind} face model")

    def _run_child(self, args: list[str], what: str) -> bool:
        """Run ``ntuhr <args>`` in a child process that a stop of the node terminates.
        True when it exited 0; otherwise the reason is logged and reported."""
        code, reason = run_child([sys.executable, "-m", "ntuhr_bringup.cli", *args], self._closing, self)
        if code is None:
            return False
        if code != 0:
            self.get_logger().warn(f"{what} failed: {reason}")
            self.diag.warn(f"{what} failed: {reason}")
            return False
        return True

    def shutdown(self) -> None:
        """Stop the frame worker and a running model training (called by the node runner
        before destroy)."""
        self._closing.set()
        self._worker.close()
        if self._loader is not None:
            self._loader.join(timeout=10)

    def destroy_node(self) -> None:
        if not self._closing.is_set():
            self.shutdown()
        super().destroy_node()

    def _save_enrolled(self, pipeline: FacePipeline) -> None:
        from ntuhr_faces.face_model import default_model_path

        name, n, views = pipeline.last_enrolled
        pipeline.last_enrolled = None
        path = str(self._values["model_path"])
        if path.lower() in ("", "report"):
            path = str(default_model_path("report" if path else "default"))
        try:
            pipeline.model.save(path)
            where = f"saved to {path}"
        except OSError as exc:
            where = f"not saved ({exc})"
        msg = f"enrolled {name!r} from {n} crops (views {sorted(set(views))}); {where}"
        self.get_logger().info(msg)
        self.diag.ok(msg, enrolled=len(pipeline.model.identities.names))
        self._status_t = time.monotonic()

    def wait_for_model(self, timeout_s: float) -> bool:
        """For tests: wait until the loader thread has finished (True if a model is in use)."""
        if self._loader is not None:
            self._loader.join(timeout_s)
        return self._pipeline.model is not None

    # -- parameters -----------------------------------------------------------------------
    def _on_parameters(self, params) -> SetParametersResult:
        values = dict(self._values)
        for p in params:
            if p.name in values:
                values[p.name] = p.value
        try:
            config = pipeline_config_from(values)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        name = str(values["enrol_name"])
        if name and name != self._values["enrol_name"]:
            try:
                with self._lock:
                    self._pipeline.start_enrolment(name, int(values["enrol_crops"]))
            except (FacesError, ValueError) as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            self.get_logger().info(f"enrolling {name!r}: look at the camera")
        with self._lock:
            self._values = values
            model = self._pipeline.model
            if model is not None and model.identities is not None:
                model.identities.margin = float(values["identity_margin"])
            if config != self._pipeline.config:
                bg = self._pipeline.background
                enrolling = self._pipeline._enrolment
                self._pipeline = FacePipeline(model, config, skin=self._pipeline.base_skin, background=bg)
                self._pipeline._enrolment = enrolling
                if bg is not None:
                    bg.config = BackgroundConfig(alpha=float(values["background_alpha"]))
        return SetParametersResult(successful=True)

    # -- frames ---------------------------------------------------------------------------
    def _to_bgr(self, msg: Image) -> np.ndarray:
        if msg.encoding not in ("rgb8", "bgr8"):
            raise BadImage(
                f"image encoding {msg.encoding!r} is not supported: the skin model needs colour "
                "(rgb8 or bgr8)"
            )
        check_image(msg, max_pixels=int(self._values["max_image_pixels"]), encodings=("rgb8", "bgr8"))
        arr = image_to_array(msg)
        return np.ascontiguousarray(arr[:, :, ::-1]) if msg.encoding == "rgb8" else arr

    def _on_image(self, msg: Image) -> None:
        """Check and convert the frame, learn the background from it while that lasts, and
        hand it to the worker (the newest one wins). Checks and background run here, in the
        callback, so that every frame counts: a bad one is refused as it comes, and the
        background is learnt from the first ``background_frames`` frames, not from those the
        worker happened to take."""
        self.diag.count("frames")
        self.rate.arrived(stamp_to_ns(msg.header.stamp) * 1e-9)
        try:
            frame = self._to_bgr(msg)
        except (ImageConversionError, BadImage) as exc:
            self.guard.reject(self.sub.topic_name, str(exc), counter="bad_frames")
            return
        self._learn_background(frame)
        if self._worker.submit((msg, frame)):
            self.diag.count("dropped_busy")

    def _learn_background(self, frame: np.ndarray) -> None:
        n_bg = int(self._values["background_frames"])
        with self._lock:
            pipeline = self._pipeline
            if n_bg <= 0 or pipeline.background is not None:
                return
            if self._bg_frames and self._bg_frames[0].shape != frame.shape:
                # the camera changed resolution while the background was learnt: start again
                self.get_logger().warn(f"frame size changed to {frame.shape[1]}x{frame.shape[0]}: "
                                       "learning the background again")
                self._bg_frames = []
            self._bg_frames.append(frame)
            if len(self._bg_frames) == n_bg:
                pipeline.background = BackgroundModel.from_frames(
                    self._bg_frames, BackgroundConfig(alpha=float(self._values["background_alpha"]))
                )
                self._bg_frames = []

    def _internal_error(self, exc: Exception) -> None:
        """A bug in the worker: said (unless the node is closing), and the worker goes on."""
        if self._closing.is_set():
            return
        self.get_logger().error(f"faces worker: {type(exc).__name__}: {exc}")
        self.diag.error(f"internal error: {type(exc).__name__}: {exc}")

    def _process(self, msg: Image, frame: np.ndarray) -> None:
        with self._lock:
            pipeline = self._pipeline
            t0 = time.perf_counter()
            try:
                faces = pipeline.process(frame)
            except FacesError as exc:
                self.guard.reject(self.sub.topic_name, str(exc), counter="bad_frames")
                return
            dt = time.perf_counter() - t0
        self._times = (self._times + [dt])[-50:]
        if pipeline.last_enrolled is not None:
            self._save_enrolled(pipeline)
        frame_id = str(self._values["optical_frame"]) or msg.header.frame_id or "left_camera_optical_frame"
        self.pub_faces.publish(faces_to_markers(faces, frame_id=frame_id, stamp=msg.header.stamp))
        if self._values["publish_image"]:
            out = array_to_image(annotate(frame, faces), "bgr8", stamp=msg.header.stamp, frame_id=frame_id)
            self.pub_image.publish(out)
        self.diag.count("faces", len(faces))
        t_msg = stamp_to_ns(msg.header.stamp) * 1e-9
        self.rate.done(t_msg)
        now = time.monotonic()
        # the status is refreshed once a second (and at once after an error), not per frame
        if now - self._status_t >= 1.0 or self.diag.level >= 2:
            self._status_t = now
            rate = self.rate.report(t_msg)
            status = self.diag.ok if pipeline.model is not None and rate.ok else self.diag.warn
            text = f"{self._mode}: {len(faces)} faces, {len(pipeline.last_tracks)} tracks"
            status(
                text if rate.ok else f"{text}; {rate.text}",
                mean_ms=f"{1000 * float(np.mean(self._times)):.1f}",
                mode=self._mode,
                **rate.values,
            )



def run_child(cmd: list[str], closing: threading.Event, holder=None) -> tuple[int | None, str]:
    """Run ``cmd``; (exit code, its last stderr line), or (None, "") when ``closing`` was set.

    The child dies with the calling thread (a parent-death signal), stays in this process's
    group (bringup kills the group before a restart), and its stderr is read as it comes (a
    chatty child must not block on a full pipe); only the last lines are kept. ``holder``
    gets the running process as ``holder._trainer``.
    """
    import collections
    import subprocess

    from ntuhr_bringup.lifetime import die_with_parent

    proc = subprocess.Popen(
        cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        text=True, errors="replace", preexec_fn=die_with_parent(),
    )
    if holder is not None:
        holder._trainer = proc
    tail: collections.deque[str] = collections.deque(maxlen=20)
    drain = threading.Thread(target=tail.extend, args=(proc.stderr,), daemon=True)
    drain.start()
    while proc.poll() is None:
        if closing.wait(0.2):
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            return None, ""
    drain.join(timeout=2)
    lines = [ln.strip() for ln in tail if ln.strip()]
    return proc.returncode, (lines[-1] if lines else f"exit code {proc.returncode}")

def main(args: list[str] | None = None) -> int:
    return run_node(FacesNode, args)


if __name__ == "__main__":
    sys.exit(main())
