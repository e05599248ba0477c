"""The per-frame face pipeline behind the /faces node (pure: numpy in, FaceObservation out).

Per frame: skin probability (optionally gated by the background model's foreground) ->
Multi-CAMSHIFT -> per track, the face-mask rule cuts the face box from the probability ->
the grey crop goes through the model's face / non-face, pose-view and identity stages.
Classification runs every ``classify_every`` frames per track, and a track's identity is the
vote of its last ``vote_frames`` answers, so one bad frame does not rename a person. Tracks
the face stage rejects (hands, arms, wooden doors) are not reported as faces. Without a
model (tracking-only) every track is reported with identity and view ``"unknown"``.
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass, field

import cv2
import numpy as np

from ntuhr_bringup.datatypes import FaceObservation
from ntuhr_faces.background import BackgroundModel
from ntuhr_faces.camshift import MultiCamShift, MultiCamShiftConfig, Track
from ntuhr_faces.classifiers import UNKNOWN
from ntuhr_faces.head import HeadModel, HeadSearchConfig
from ntuhr_faces.mask import FaceMaskConfig, face_box
from ntuhr_faces.model import FaceModel
from ntuhr_faces.skin import SkinModel, check_colour_image


@dataclass(frozen=True)
class PipelineConfig:
    """Parameters of :class:`FacePipeline`.

    classify_every : run the classifier stages on a track every N frames.
    vote_frames : identity / view / face votes kept per track.
    head_refine : give new members an elliptical head model (robust to turning heads).
    crop_margin : the face box is enlarged by this fraction on each side for the crop.
    min_face_votes : share of positive face votes needed to report a track as a face.
    """

    tracker: MultiCamShiftConfig = field(default_factory=MultiCamShiftConfig)
    mask: FaceMaskConfig = field(default_factory=FaceMaskConfig)
    head: HeadSearchConfig = field(default_factory=HeadSearchConfig)
    classify_every: int = 3
    vote_frames: int = 7
    head_refine: bool = False
    crop_margin: float = 0.1
    min_face_votes: float = 0.5

    def __post_init__(self) -> None:
        if self.classify_every < 1:
            raise ValueError(f"classify_every {self.classify_every} must be >= 1")
        if self.vote_frames < 1:
            raise ValueError(f"vote_frames {self.vote_frames} must be >= 1")
        if not (0.0 <= self.crop_margin <= 1.0):
            raise ValueError(f"crop_margin {self.crop_margin} must lie in [0, 1]")
        if not (0.0 <= self.min_face_votes <= 1.0):
            raise ValueError(f"min_face_votes {self.min_face_votes} must lie in [0, 1]")


@dataclass
class _TrackMemory:
    faces: deque = field(default_factory=deque)
    ids: deque = field(default_factory=deque)
    views: deque = field(default_factory=deque)
    last_classified: int = -(10**9)


class FacePipeline:
    """Frame-by-frame multi-face tracking and recognition."""

    def __init__(
        self,
        model: FaceModel | None,
        config: PipelineConfig | None = None,
        skin: SkinModel | None = None,
        background: BackgroundModel | None = None,
    ):
        self.model = model
        self.config = config or PipelineConfig()
        self.skin = skin or (model.skin if model is not None else SkinModel())
        self.background = background
        self.tracker = MultiCamShift(self.config.tracker)
        self._memory: dict[int, _TrackMemory] = {}
        self._frame = 0
        self.last_tracks: list[Track] = []
        self.last_probability: np.ndarray | None = None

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
        tracks = self.tracker.step(prob, frame=img if c.head_refine else None)
        self.last_tracks = tracks
        self.last_probability = prob
        live = {t.track_id for t in tracks}
        for tid in list(self._memory):
            if tid not in live:
                del self._memory[tid]
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        H, W = gray.shape
        todo: list[tuple[Track, tuple[int, int, int, int], np.ndarray]] = []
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
            if self.model is not None and self._frame - mem.last_classified >= c.classify_every:
                x, y, w, h = fb
                mx, my = int(c.crop_margin * w), int(c.crop_margin * h)
                x0, y0 = max(0, x - mx), max(0, y - my)
                x1, y1 = min(W, x + w + mx), min(H, y + h + my)
                if x1 - x0 >= 4 and y1 - y0 >= 4:
                    todo.append((t, fb, gray[y0:y1, x0:x1]))
                    mem.last_classified = self._frame
        if todo:
            results = self.model.classify([crop for _, _, crop in todo])
            for (t, _, _), r in zip(todo, results, strict=True):
                mem = self._memory[t.track_id]
                for q, v in ((mem.faces, r.is_face), (mem.views, r.view)):
                    q.append(v)
                    while len(q) > c.vote_frames:
                        q.popleft()
                mem.ids.append((r.identity, r.confidence) if r.is_face else (UNKNOWN, 0.0))
                while len(mem.ids) > c.vote_frames:
                    mem.ids.popleft()
        out = []
        for t in tracks:
            if t.state == "coasting":
                continue
            mem = self._memory[t.track_id]
            if self.model is not None:
                if not mem.faces or np.mean(mem.faces) < c.min_face_votes:
                    continue
                identity, conf = _vote(mem.ids)
                view = Counter(mem.views).most_common(1)[0][0]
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
        return out


def _vote(ids: deque) -> tuple[str, float]:
    """Most frequent identity of the window; confidence = its share x its mean confidence."""
    if not ids:
        return UNKNOWN, 0.0
    counts = Counter(name for name, _ in ids)
    name, n = counts.most_common(1)[0]
    mean_conf = float(np.mean([cf for nm, cf in ids if nm == name]))
    return name, n / len(ids) * mean_conf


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
