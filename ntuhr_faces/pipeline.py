"""The per-frame face pipeline behind the /faces node (pure: numpy in, FaceObservation out).

Per frame: skin probability (optionally gated by the background model's foreground) ->
Multi-CAMSHIFT -> per track, the face-mask rule cuts the face box from the probability ->
the grey crop goes through the model's face / non-face, pose-view and identity stages.
Classification runs every ``classify_every`` frames per track, and a track's identity is the
vote of its last ``vote_frames`` answers, so one bad frame does not rename a person. A track
is reported once the face stage has confirmed it (``confirm_votes`` positive answers) and
stays reported while it is tracked, also when the head turns away; tracks it never confirms
(hands, arms, wooden doors) are not reported as faces. Without a model (tracking-only)
every track is reported with identity and view ``"unknown"``.

The skin model adapts to the camera: the Gaussian of confirmed faces' inner pixels is merged
in every ``adapt_every`` frames, never drifting more than ``adapt_max_distance`` from where
it started. :meth:`FacePipeline.start_enrolment` enrols a person live from the next crops of
the nearest confirmed face.
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from ntuhr_common.types import FaceObservation
from ntuhr_faces.appearance import AppearanceConfig, AppearanceModel
from ntuhr_faces.background import BackgroundModel
from ntuhr_faces.camshift import MultiCamShift, MultiCamShiftConfig, Track
from ntuhr_faces.classifiers import UNKNOWN
from ntuhr_faces.errors import TrainingError
from ntuhr_faces.face_model import FaceModel
from ntuhr_faces.head import HeadModel, HeadSearchConfig
from ntuhr_faces.mask import FaceMaskConfig, face_box
from ntuhr_faces.skin import SkinModel, check_colour_image


@dataclass(frozen=True)
class PipelineConfig:
    """Parameters of :class:`FacePipeline`.

    classify_every : run the classifier stages on a track every N frames.
    vote_frames : identity / view / face votes kept per track.
    head_refine : give new members an elliptical head model (robust to turning heads).
    appearance_refine : give a track its own adaptive appearance
        (:mod:`ntuhr_faces.appearance`) once the face stage has confirmed it (tracking-only:
        when it starts); it then no longer follows the shared skin image (dim light,
        skin-coloured surroundings, small faces). ``appearance`` holds its parameters.
    crop_margin : the face box is enlarged by this fraction on each side for the crop.
    face_threshold : face / non-face decision value above which a crop counts as a face
        (below the detector's own 0: the vote over frames does the rest).
    confirm_votes : positive face answers that confirm a track as a face; a confirmed track
        is reported while it is tracked (also when the head turns away), until a whole
        window of ``vote_frames`` answers rejects it.
    adapt_skin : weight with which the skin Gaussian learnt from confirmed faces of *this*
        camera is merged into the skin model every ``adapt_every`` frames (0: off).
    adapt_max_distance : samples whose mean chrominance lies farther than this (Mahalanobis)
        from the starting skin model are ignored, and the model never drifts farther.
    """

    tracker: MultiCamShiftConfig = field(default_factory=MultiCamShiftConfig)
    mask: FaceMaskConfig = field(default_factory=FaceMaskConfig)
    head: HeadSearchConfig = field(default_factory=HeadSearchConfig)
    classify_every: int = 3
    vote_frames: int = 7
    head_refine: bool = False
    appearance_refine: bool = False
    appearance: AppearanceConfig = field(default_factory=AppearanceConfig)
    crop_margin: float = 0.1
    face_threshold: float = -0.25
    confirm_votes: int = 2
    adapt_skin: float = 0.1
    adapt_every: int = 10
    adapt_max_distance: float = 3.0

    @classmethod
    def report(cls, **overrides) -> PipelineConfig:
        """The report's face pipeline (section 4; docs/faces.md "Report mode"):
        Multi-CAMSHIFT step 4 discards a divergent member's position, size and velocity
        (``divergence="report"``); no elliptical head refinement and no online skin
        adaptation (both additions of ours). The report's classifier stages (grey-pattern
        eigenfaces face / non-face, background-masked eigenfaces) are a model's, not the
        pipeline's: see :func:`ntuhr_faces.classifiers.report_face_config`."""
        base = {"tracker": MultiCamShiftConfig(divergence="report"), "head_refine": False, "adapt_skin": 0.0}
        return cls(**{**base, **overrides})

    def __post_init__(self) -> None:
        if self.classify_every < 1:
            raise ValueError(f"classify_every {self.classify_every} must be >= 1")
        if self.vote_frames < 1:
            raise ValueError(f"vote_frames {self.vote_frames} must be >= 1")
        if not (0.0 <= self.crop_margin <= 1.0):
            raise ValueError(f"crop_margin {self.crop_margin} must lie in [0, 1]")
        if not (0.0 <= self.adapt_skin <= 1.0) or self.adapt_every < 1:
            raise ValueError("adapt_skin must lie in [0, 1] and adapt_every be >= 1")
        if not (self.adapt_max_distance > 0):
            raise ValueError(f"adapt_max_distance {self.adapt_max_distance} must be positive")
        if not np.isfinite(self.face_threshold):
            raise ValueError(f"face_threshold {self.face_threshold} must be finite")
        if not (1 <= self.confirm_votes <= self.vote_frames):
            raise ValueError(
                f"confirm_votes {self.confirm_votes} must lie in 1..vote_frames ({self.vote_frames})"
            )


@dataclass
class _TrackMemory:
    faces: deque = field(default_factory=deque)
    ids: deque = field(default_factory=deque)
    views: deque = field(default_factory=deque)
    last_classified: int = -(10**9)
    confirmed: bool = False


class FacePipeline:
    """Frame-by-frame multi-face tracking and recognition."""

    def __init__(
        self,
        model: FaceModel | None,
        config: PipelineConfig | None = None,
        skin: SkinModel | None = None,
        background: BackgroundModel | None = None,
        rng: np.random.Generator | None = None,
    ):
        self.model = model
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.config = config or PipelineConfig()
        self.skin = skin or (model.skin if model is not None else SkinModel())
        self.base_skin = self.skin
        self._skin_samples: list[np.ndarray] = []
        self.background = background
        self.tracker = MultiCamShift(self.config.tracker)
        self._memory: dict[int, _TrackMemory] = {}
        self._frame = 0
        self.last_tracks: list[Track] = []
        self.last_probability: np.ndarray | None = None
        self._enrolment: tuple[str, int, list[np.ndarray]] | None = None
        self.last_enrolled: tuple[str, int, list[str]] | None = None  # (name, crops, views)

    # -- live enrolment ---------------------------------------------------------------------
    def start_enrolment(self, name: str, n_crops: int = 8) -> None:
        """Enrol ``name`` from the next ``n_crops`` face crops of the largest confirmed track.

        Crops are taken at the classifier's rate (every ``classify_every`` frames), only when
        the face stage accepts them; when enough are collected the person is enrolled with
        :meth:`FaceModel.enrol` (their SVMs only) and ``last_enrolled`` is set.
        """
        if self.model is None or self.model.identities is None:
            raise TrainingError("tracking-only: there is no identity stage to enrol into")
        self.model.identities._check_name(name)
        if n_crops < 1:
            raise ValueError(f"n_crops {n_crops} must be positive")
        self._enrolment = (name, int(n_crops), [])
        self.last_enrolled = None

    @property
    def enrolment(self) -> tuple[str, int, int] | None:
        """(name, crops collected, crops needed) of the enrolment in progress, or None."""
        if self._enrolment is None:
            return None
        name, n, crops = self._enrolment
        return name, len(crops), n

    def cancel_enrolment(self) -> None:
        self._enrolment = None

    def _adapt_skin(self, pixels: np.ndarray) -> None:
        """Merge the Gaussian of confirmed faces' pixels into the skin model (bounded drift)."""
        c = self.config
        try:
            fit = SkinModel.fit(pixels, self.base_skin.hsv, min_samples=30)
        except TrainingError:
            return
        if self.base_skin.mahalanobis(fit.mean_cbcr) > c.adapt_max_distance:
            return  # not skin as we know it (a mis-confirmed track): ignore
        new = self.skin.merged(fit, c.adapt_skin)
        if self.base_skin.mahalanobis(new.mean_cbcr) <= c.adapt_max_distance:
            self.skin = new

    def _collect_enrolment(self, todo, best, c: PipelineConfig) -> None:
        name, n, crops = self._enrolment
        cands = [
            (t.box[2] * t.box[3], crop)
            for (t, _), (crop, score) in zip(todo, best, strict=True)
            if score > c.face_threshold and self._memory[t.track_id].confirmed
        ]
        if not cands:
            return
        crops.append(max(cands, key=lambda a: a[0])[1].copy())  # the largest (nearest) face
        if len(crops) >= n:
            views = self.model.enrol(name, crops, self.rng)
            self.last_enrolled = (name, len(crops), views)
            self._enrolment = None

    @staticmethod
    def _crop(gray: np.ndarray, box, margin: float) -> np.ndarray | None:
        H, W = gray.shape
        x, y, w, h = box
        mx, my = int(margin * w), int(margin * h)
        x0, y0 = max(0, x - mx), max(0, y - my)
        x1, y1 = min(W, x + w + mx), min(H, y + h + my)
        return gray[y0:y1, x0:x1] if x1 - x0 >= 4 and y1 - y0 >= 4 else None

    @property
    def tracking_only(self) -> bool:
        return self.model is None

    def process(self, frame_bgr: np.ndarray) -> list[FaceObservation]:
        """Track and recognise the faces of one (H, W, 3) uint8 BGR frame."""
        img = check_colour_image(frame_bgr)
        self._frame += 1
        prob = self.skin.probability(img)
        if self.background is not None:
            if self.background.shape[:2] != img.shape[:2]:
                self.background = None  # the camera changed resolution: drop the model
            else:
                fg = self.background.foreground(img)
                prob[~fg] = 0
                self.background.update(img, fg)
        c = self.config
        tracks = self.tracker.step(prob, frame=img if c.head_refine or c.appearance_refine else None)
        self.last_tracks = tracks
        self.last_probability = prob
        live = {t.track_id for t in tracks}
        for tid in list(self._memory):
            if tid not in live:
                del self._memory[tid]
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        H, W = gray.shape
        todo: list[tuple[Track, list[np.ndarray]]] = []
        boxes: dict[int, tuple[int, int, int, int]] = {}
        for t in tracks:
            if c.head_refine and t.state == "new" and not self.tracker.has_head(t.track_id):
                try:
                    self.tracker.attach_head(t.track_id, HeadModel.learn(img, t.box, c.head))
                except ValueError:
                    pass  # a degenerate first window: track on skin alone
            fb = face_box(prob, t.box, c.mask) or t.box
            boxes[t.track_id] = fb
            mem = self._memory.setdefault(t.track_id, _TrackMemory())
            if self.model is not None and t.state != "coasting" and (
                self._frame - mem.last_classified >= c.classify_every
            ):
                # two framings compete: the face-mask box and the tracker's window
                crops = [self._crop(gray, b, c.crop_margin) for b in (fb, t.box)]
                crops = [cr for cr in crops if cr is not None]
                if crops:
                    todo.append((t, crops))
                    mem.last_classified = self._frame
        if todo:
            flat = [cr for _, crops in todo for cr in crops]
            scores = self.model.face.score(flat) if self.model.face is not None else np.zeros(len(flat))
            best, k = [], 0
            for _, crops in todo:
                j = int(np.argmax(scores[k : k + len(crops)]))
                best.append((crops[j], float(scores[k + j])))
                k += len(crops)
            results = self.model.classify([b for b, _ in best], face_scores=[sc for _, sc in best])
            if self._enrolment is not None:
                self._collect_enrolment(todo, best, c)
            for (t, _), (_, score), r in zip(todo, best, results, strict=True):
                mem = self._memory[t.track_id]
                is_face = score > c.face_threshold
                _push(mem.faces, is_face, c.vote_frames)
                if is_face:  # a turned-away head says nothing about who it is
                    _push(mem.views, r.view, c.vote_frames)
                    _push(mem.ids, (r.identity, r.confidence), c.vote_frames)
                    if sum(mem.faces) >= c.confirm_votes:
                        mem.confirmed = True
                    if mem.confirmed and c.adapt_skin > 0:
                        x, y, w, h = boxes[t.track_id]  # the inner half: cheeks and nose
                        inner = img[y + h // 4 : y + 3 * h // 4, x + w // 4 : x + 3 * w // 4]
                        self._skin_samples.append(inner.reshape(-1, 3))
                elif len(mem.faces) == c.vote_frames and not any(mem.faces):
                    mem.confirmed = False  # a whole window of rejections: not a face after all
        if c.appearance_refine:
            for t in tracks:
                mem = self._memory[t.track_id]
                if (t.state != "coasting" and (mem.confirmed or self.model is None)
                        and not self.tracker.has_appearance(t.track_id)):
                    try:
                        self.tracker.attach_appearance(t.track_id, AppearanceModel(img, t.box, c.appearance))
                    except ValueError:
                        pass  # a degenerate window: it keeps following the skin image
        if self._frame % c.adapt_every == 0 and self._skin_samples:
            self._adapt_skin(np.concatenate(self._skin_samples))
            self._skin_samples = []
        out = []
        for t in tracks:
            if t.state == "coasting":
                continue
            mem = self._memory[t.track_id]
            if self.model is not None:
                if not mem.confirmed:
                    continue
                identity, conf = _vote(mem.ids)
                view = Counter(mem.views).most_common(1)[0][0] if mem.views else UNKNOWN
            else:
                identity, conf, view = UNKNOWN, float(t.density), UNKNOWN
            out.append(
                FaceObservation(
                    t.track_id,
                    tuple(int(v) for v in boxes[t.track_id]),
                    identity,
                    float(np.clip(conf, 0.0, 1.0)),
                    view,
                    extra={"density": float(t.density), "age": float(t.age)},
                )
            )
        return _one_place_per_person(out)


def _one_place_per_person(faces: list[FaceObservation]) -> list[FaceObservation]:
    """A person is in one place at a time: when several tracks carry the same name in one
    frame, the most confident keeps it and the others become ``unknown`` (a skin-coloured
    patch voted into someone's name must not put them in two places)."""
    best: dict[str, FaceObservation] = {}
    for f in faces:
        if f.identity != UNKNOWN and (f.identity not in best or f.confidence > best[f.identity].confidence):
            best[f.identity] = f
    return [f if f.identity == UNKNOWN or best[f.identity] is f
            else replace(f, identity=UNKNOWN, extra={**f.extra, "name_taken_by": float(best[f.identity].track_id)})
            for f in faces]


def _push(q: deque, value, n: int) -> None:
    q.append(value)
    while len(q) > n:
        q.popleft()


def _vote(ids: deque) -> tuple[str, float]:
    """Most frequent identity of the window; confidence = its share x its mean confidence."""
    if not ids:
        return UNKNOWN, 0.0
    counts = Counter(name for name, _ in ids)
    name, n = counts.most_common(1)[0]
    mean_conf = float(np.mean([cf for nm, cf in ids if nm == name]))
    return name, n / len(ids) * mean_conf


def photo_face_crop(
    model: FaceModel,
    photo_bgr: np.ndarray,
    config: PipelineConfig | None = None,
    settle_frames: int = 5,
    max_side_px: int = 640,
) -> tuple[np.ndarray, float] | None:
    """The grey crop :meth:`FacePipeline.process` would classify for the largest face of a
    still photo, and its face score (None when the skin model finds no face region).

    The photo (shrunk to ``max_side_px`` at most) is tracked as ``settle_frames`` identical
    frames, so CamShift's window settles; the face-mask box and the window then compete as
    in the pipeline (the higher face score wins). Enrolling from these crops frames a
    gallery's faces the way the live camera's faces are framed.

    Parameters
    ----------
    photo_bgr : (H, W, 3) uint8 BGR photo of one person (the face its largest skin region).
    """
    img = check_colour_image(photo_bgr, "photo")
    if settle_frames < 1:
        raise ValueError(f"settle_frames {settle_frames} must be positive")
    c = config or PipelineConfig()
    scale = max_side_px / max(img.shape[:2])
    if scale < 1.0:
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    prob = model.skin.probability(img)
    tracker = MultiCamShift(c.tracker)
    for _ in range(settle_frames):
        tracks = [t for t in tracker.step(prob) if t.state != "coasting"]
    if not tracks:
        return None
    t = max(tracks, key=lambda tr: tr.box[2] * tr.box[3])
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    fb = face_box(prob, t.box, c.mask) or t.box
    crops = [cr for cr in (FacePipeline._crop(gray, b, c.crop_margin) for b in (fb, t.box)) if cr is not None]
    if not crops:
        return None
    scores = model.face.score(crops) if model.face is not None else np.zeros(len(crops))
    j = int(np.argmax(scores))
    return crops[j], float(scores[j])


def annotate(frame_bgr: np.ndarray, faces: list[FaceObservation]) -> np.ndarray:
    """A copy of the frame with each face's box, track id, identity and view drawn."""
    out = check_colour_image(frame_bgr).copy()
    for f in faces:
        x, y, w, h = f.box
        colour = (0, 200, 0) if f.identity != UNKNOWN else (0, 160, 255)
        cv2.rectangle(out, (x, y), (x + w, y + h), colour, 1)
        label = f"{f.track_id}:{f.identity} {f.view} {f.confidence:.2f}"
        cv2.putText(out, label, (x, max(8, y - 3)), cv2.FONT_HERSHEY_PLAIN, 0.8, colour, 1)
    return out
