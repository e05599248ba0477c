"""Multi-CAMSHIFT: several CamShift trackers sharing one probability image (report 4.2).

The report's six steps, per frame:

1. **Probability image.** The caller passes a (H, W) uint8 probability map (the skin
   back-projection, optionally multiplied by the background model's foreground mask); a
   pyramid of it is built (``pyramid_levels``) for the multi-resolution search.
2. **Ordered tracking with masking.** Members are visited in *sort-index* order; each runs
   CamShift (``cv2.meanShift`` on the coarse level, then ``cv2.CamShift`` at full resolution
   from the up-scaled window) on a working copy of the map in which the windows of all the
   members before it have been zeroed, so two members never lock onto one target.
3. **Divergence.** A member whose window ends almost empty (density below ``min_density``),
   explodes in size (``max_area_fraction``) or collapses is *divergent*: it keeps its
   predicted window (constant-velocity coasting) and is re-initialised on the nearest new
   blob found in step 4 within its gate.
4. **New targets.** The residual map (every member's window zeroed) is thresholded on the
   coarse level; connected components of sufficient area not claimed by a coasting member
   become new members, appended at the end of the sort order.
5. **Removal and the sort-index method.** Members coasting for more than
   ``max_missed_frames`` are removed; the sort indices of the survivors are compacted
   (0..n-1, relative order kept), so the oldest, most established targets keep priority.
6. **Output.** One :class:`Track` per member: a stable ``track_id`` (never reused), its box,
   rotated-rectangle angle, density and state.

Crossings: while a member's predicted window overlaps another member's, its velocity and
size are frozen and its position follows the prediction more than the measurement, so
identities survive two targets passing through each other.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ntuhr_faces.appearance import AppearanceModel
from ntuhr_faces.errors import BadImage
from ntuhr_faces.head import HeadModel

Box = tuple[int, int, int, int]


@dataclass(frozen=True)
class MultiCamShiftConfig:
    """Parameters of :class:`MultiCamShift` (pixel quantities at full resolution).

    max_members : most targets tracked at once.
    pyramid_levels : coarse search level (0: full resolution only; 1: half; 2: quarter).
    max_iterations, epsilon_px : CamShift / meanShift termination.
    detect_threshold : residual probability (0..255) that seeds a new member.
    min_blob_area_px : smallest connected region accepted as a new target [px].
    min_density : mean probability / 255 in a window below which the member is lost.
    max_area_fraction : a window larger than this fraction of the image has diverged.
    max_scale_change : largest per-frame change of window width or height (ratio).
    max_missed_frames : frames a member may coast before it is removed.
    velocity_gain : weight of a new velocity measurement (exponential smoothing).
    occluded_gain : weight of the measured position while occluded (rest: prediction).
    gate_factor : re-initialisation gate, in window diagonals from the prediction.
    detect_every : run new-target detection every N frames (divergent members always).
    head_min_similarity : a member with a head model is lost when the colour histogram
        intersection of its best ellipse falls below this.
    mask_margin : a member's window is zeroed for later members and for detection grown by
        this fraction of its size on each side (blob fringes do not spawn ghost members).
    divergence : what step 4 keeps of a divergent member. ``"keep"`` (default): it coasts on
        its velocity and is re-initialised at its old size. ``"report"`` (the report: "wrong
        information ... position, size" is discarded): it stops where it was last tracked,
        its velocity is dropped and it is re-initialised with the new blob's CAMSHIFT
        window (position and size).
    """

    max_members: int = 6
    pyramid_levels: int = 1
    max_iterations: int = 10
    epsilon_px: float = 1.0
    detect_threshold: int = 96
    min_blob_area_px: int = 60
    min_density: float = 0.10
    max_area_fraction: float = 0.5
    max_scale_change: float = 1.2
    max_missed_frames: int = 8
    velocity_gain: float = 0.5
    occluded_gain: float = 0.2
    gate_factor: float = 1.5
    detect_every: int = 1
    mask_margin: float = 0.25
    head_min_similarity: float = 0.05
    divergence: str = "keep"

    def __post_init__(self) -> None:
        if self.divergence not in ("keep", "report"):
            raise ValueError(f"divergence {self.divergence!r} must be 'keep' or 'report'")
        if self.max_members < 1:
            raise ValueError(f"max_members {self.max_members} must be at least 1")
        if not (0 <= self.pyramid_levels <= 3):
            raise ValueError(f"pyramid_levels {self.pyramid_levels} must lie in 0..3")
        if self.max_iterations < 1 or not (self.epsilon_px > 0):
            raise ValueError("max_iterations must be >= 1 and epsilon_px > 0")
        if not (0 < self.detect_threshold <= 255):
            raise ValueError(f"detect_threshold {self.detect_threshold} must lie in 1..255")
        if self.min_blob_area_px < 1:
            raise ValueError(f"min_blob_area_px {self.min_blob_area_px} must be positive")
        if not (0.0 <= self.min_density < 1.0):
            raise ValueError(f"min_density {self.min_density} must lie in [0, 1)")
        if not (0.0 < self.max_area_fraction <= 1.0):
            raise ValueError(f"max_area_fraction {self.max_area_fraction} must lie in (0, 1]")
        if not (self.max_scale_change >= 1.0):
            raise ValueError(f"max_scale_change {self.max_scale_change} must be >= 1")
        if self.max_missed_frames < 0:
            raise ValueError(f"max_missed_frames {self.max_missed_frames} must be >= 0")
        for name in ("velocity_gain", "occluded_gain"):
            if not (0.0 <= getattr(self, name) <= 1.0):
                raise ValueError(f"{name} {getattr(self, name)} must lie in [0, 1]")
        if not (self.gate_factor > 0):
            raise ValueError(f"gate_factor {self.gate_factor} must be positive")
        if not (0.0 <= self.mask_margin <= 1.0):
            raise ValueError(f"mask_margin {self.mask_margin} must lie in [0, 1]")
        if not (0.0 <= self.head_min_similarity <= 1.0):
            raise ValueError(f"head_min_similarity {self.head_min_similarity} must lie in [0, 1]")
        if self.detect_every < 1:
            raise ValueError(f"detect_every {self.detect_every} must be >= 1")


@dataclass(frozen=True)
class Track:
    """One member's output for one frame.

    box : (x, y, w, h) [px], top-left origin, clipped to the image.
    angle_deg : orientation of CamShift's rotated rectangle.
    density : mean probability / 255 inside the box.
    state : "new", "tracking", "occluded" or "coasting".
    """

    track_id: int
    order: int
    box: Box
    angle_deg: float
    density: float
    state: str
    age: int


@dataclass
class _Member:
    track_id: int
    order: int
    cx: float
    cy: float
    w: float
    h: float
    vx: float = 0.0
    vy: float = 0.0
    angle: float = 0.0
    density: float = 1.0
    age: int = 0
    missed: int = 0
    state: str = "new"
    head: HeadModel | None = None
    appearance: AppearanceModel | None = None

    def predicted(self) -> tuple[float, float, float, float]:
        return self.cx + self.vx, self.cy + self.vy, self.w, self.h


def _box(cx: float, cy: float, w: float, h: float, shape: tuple[int, int]) -> Box:
    """Integer (x, y, w, h) of a centred box, clipped to an image of ``shape`` (H, W)."""
    H, W = shape
    w = max(2.0, min(w, W))
    h = max(2.0, min(h, H))
    x0 = int(round(min(max(cx - w / 2, 0), W - w)))
    y0 = int(round(min(max(cy - h / 2, 0), H - h)))
    return x0, y0, int(round(w)), int(round(h))


def iou(a: Box | tuple[float, ...], b: Box | tuple[float, ...]) -> float:
    """Intersection over union of two (x, y, w, h) boxes."""
    ix = max(0.0, min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = a[2] * a[3] + b[2] * b[3] - inter
    return float(inter / union) if union > 0 else 0.0


class MultiCamShift:
    """The Multi-CAMSHIFT tracker (see the module docstring for the six steps).

    State lives in the object; call :meth:`step` once per frame with the probability image.
    """

    def __init__(self, config: MultiCamShiftConfig | None = None):
        self.config = config or MultiCamShiftConfig()
        self._members: list[_Member] = []
        self._next_id = 1
        self._frame = 0
        self._shape: tuple[int, int] = (1 << 30, 1 << 30)
        self._claimed: list[Box] = []  # windows zeroed so far this frame (step 2's masking)
        c = self.config
        self._criteria = (
            cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT,
            c.max_iterations,
            c.epsilon_px,
        )

    # -- public API -------------------------------------------------------------------
    @property
    def tracks(self) -> list[Track]:
        return [self._track(m) for m in self._members]

    def reset(self) -> None:
        """Forget all members (track ids keep increasing)."""
        self._members.clear()

    def add(
        self,
        box: tuple[float, float, float, float],
        head: HeadModel | None = None,
        appearance: AppearanceModel | None = None,
    ) -> int:
        """Start a member on ``box`` (x, y, w, h) [px]; returns its track id.

        ``head``: an optional :class:`~ntuhr_faces.head.HeadModel`; such a member is refined
        every frame by the elliptical head search (pass ``frame`` to :meth:`step`).
        ``appearance``: an optional :class:`~ntuhr_faces.appearance.AppearanceModel`; such a
        member is moved on its own target-vs-surround back-projection and grey template
        instead of the shared probability image (pass ``frame`` to :meth:`step`).
        """
        x, y, w, h = (float(v) for v in box)
        if not (w > 0 and h > 0) or not np.all(np.isfinite([x, y, w, h])):
            raise ValueError(f"initial box {box} must be finite with positive width and height")
        if len(self._members) >= self.config.max_members:
            raise ValueError(f"already tracking max_members={self.config.max_members} targets")
        m = _Member(self._next_id, len(self._members), x + w / 2, y + h / 2, w, h, head=head,
                    appearance=appearance)
        self._next_id += 1
        self._members.append(m)
        return m.track_id

    def attach_head(self, track_id: int, head: HeadModel | None) -> None:
        """Give (or take away) a member's head model."""
        for m in self._members:
            if m.track_id == track_id:
                m.head = head
                return
        raise KeyError(f"no member with track id {track_id}")

    def has_head(self, track_id: int) -> bool:
        return any(m.track_id == track_id and m.head is not None for m in self._members)

    def attach_appearance(self, track_id: int, appearance: AppearanceModel | None) -> None:
        """Give (or take away) a member's own appearance model (see :meth:`add`)."""
        for m in self._members:
            if m.track_id == track_id:
                m.appearance = appearance
                return
        raise KeyError(f"no member with track id {track_id}")

    def has_appearance(self, track_id: int) -> bool:
        return any(m.track_id == track_id and m.appearance is not None for m in self._members)

    def step(
        self, prob: np.ndarray, detect: bool = True, frame: np.ndarray | None = None
    ) -> list[Track]:
        """Advance all members by one frame.

        Parameters
        ----------
        prob : (H, W) uint8 probability image (e.g. the skin back-projection).
        detect : look for new targets in the residual (False: track existing members only).
        frame : (H, W, 3) uint8 BGR frame, needed by members that carry a head model.

        Returns
        -------
        The tracks in sort-index order.
        """
        p = np.asarray(prob)
        if p.ndim != 2 or p.size == 0 or p.dtype != np.uint8:
            raise BadImage(f"probability image must be a non-empty (H, W) uint8 array, got {p.dtype} {p.shape}")
        c = self.config
        H, W = p.shape
        self._shape = (H, W)
        self._frame += 1
        levels = c.pyramid_levels if min(H, W) >> c.pyramid_levels >= 16 else 0
        scale = 1 << levels
        work = p.copy()
        coarse = work
        for _ in range(levels):
            coarse = cv2.pyrDown(coarse)
        coarse = coarse.copy()
        self._coarse, self._scale = coarse, scale
        predicted = [m.predicted() for m in self._members]
        if frame is not None and np.asarray(frame).shape[:2] != (H, W):
            raise BadImage(f"frame {np.asarray(frame).shape} does not match the probability {p.shape}")
        self._claimed = []
        for i, m in enumerate(self._members):  # sorted by order
            self._track_member(m, i, predicted, work, coarse, scale, frame)
        # step 5: removal and sort-index compaction
        self._members = [m for m in self._members if m.missed <= c.max_missed_frames]
        for k, m in enumerate(self._members):
            m.order = k
        # step 4: new targets and re-initialisation of divergent members
        coasting = [m for m in self._members if m.state == "coasting"]
        if coasting or (detect and self._frame % c.detect_every == 0):
            self._detect(coarse, scale, work, detect)
        return self.tracks

    # -- internals ----------------------------------------------------------------------
    def _track(self, m: _Member) -> Track:
        return Track(
            m.track_id,
            m.order,
            _box(m.cx, m.cy, m.w, m.h, self._shape),
            m.angle,
            m.density,
            m.state,
            m.age,
        )

    def _zero(self, work: np.ndarray, coarse: np.ndarray, box: Box, scale: int) -> None:
        x, y, w, h = box
        mx, my = int(self.config.mask_margin * w), int(self.config.mask_margin * h)
        x, y, w, h = max(0, x - mx), max(0, y - my), w + 2 * mx, h + 2 * my
        self._claimed.append((x, y, w, h))
        work[y : y + h, x : x + w] = 0
        x0, y0 = x // scale, y // scale
        x1, y1 = -(-(x + w) // scale), -(-(y + h) // scale)
        coarse[y0:y1, x0:x1] = 0

    def _track_member(
        self,
        m: _Member,
        index: int,
        predicted: list[tuple[float, float, float, float]],
        work: np.ndarray,
        coarse: np.ndarray,
        scale: int,
        frame: np.ndarray | None = None,
    ) -> None:
        c = self.config
        H, W = work.shape
        pcx, pcy, pw, ph = predicted[index]
        pbox = _box(pcx, pcy, pw, ph, (H, W))
        grown = _box(pcx, pcy, pw * 1.2, ph * 1.2, (H, W))
        occluded = any(
            iou(grown, _box(q[0], q[1], q[2] * 1.2, q[3] * 1.2, (H, W))) > 0.0
            for j, q in enumerate(predicted)
            if j != index
        )
        if m.appearance is not None and frame is not None:
            self._track_appearance(m, pcx, pcy, occluded, work, coarse, scale, frame)
            return
        # multi-resolution: locate on the coarse level, refine at full resolution
        if scale > 1:
            cb = (
                pbox[0] // scale,
                pbox[1] // scale,
                max(1, pbox[2] // scale),
                max(1, pbox[3] // scale),
            )
            _, cb = cv2.meanShift(coarse, cb, self._criteria)
            start = _box(
                (cb[0] + cb[2] / 2) * scale, (cb[1] + cb[3] / 2) * scale, pw, ph, (H, W)
            )
        else:
            start = pbox
        rot, win = cv2.CamShift(work, start, self._criteria)
        (rcx, rcy), (rw, rh), angle = rot
        ok = win[2] > 0 and win[3] > 0 and np.isfinite(rcx) and np.isfinite(rcy)
        if ok:
            mcx, mcy = win[0] + win[2] / 2, win[1] + win[3] / 2
            s = c.max_scale_change
            nw = float(np.clip(win[2], m.w / s, m.w * s))
            nh = float(np.clip(win[3], m.h / s, m.h * s))
            if occluded:
                nw, nh = m.w, m.h
                g = c.occluded_gain
                mcx, mcy = pcx + g * (mcx - pcx), pcy + g * (mcy - pcy)
            box = _box(mcx, mcy, nw, nh, (H, W))
            area = box[2] * box[3]
            density = float(work[box[1] : box[1] + box[3], box[0] : box[0] + box[2]].mean()) / 255.0
            ok = density >= c.min_density and area <= c.max_area_fraction * H * W and area >= 4
        if m.head is not None and frame is not None:
            # elliptical head refinement from CamShift's answer (or the prediction)
            # CamShift's answer and the prediction compete inside one candidate set: skin can
            # pull CamShift onto a skin-coloured distractor, the head cues then keep the head
            alt = ((mcx, mcy),) if ok else ()
            hx, hy, ha, hb, sim = m.head.refine(frame, pcx, pcy, m.w / 2, m.h / 2, alt)
            ok = sim >= c.head_min_similarity
            if ok:
                mcx, mcy, nw, nh = hx, hy, 2 * ha, 2 * hb
                box = _box(mcx, mcy, nw, nh, (H, W))
                density = float(sim)
        if ok:
            if not occluded:
                a = c.velocity_gain
                m.vx = (1 - a) * m.vx + a * (mcx - m.cx)
                m.vy = (1 - a) * m.vy + a * (mcy - m.cy)
            m.cx, m.cy, m.w, m.h = mcx, mcy, nw, nh
            m.angle = float(angle)
            m.density = density
            m.missed = 0
            m.state = "occluded" if occluded else ("new" if m.age == 0 else "tracking")
            self._zero(work, coarse, box, scale)
        else:
            self._diverge(m, pcx, pcy)
        m.age += 1

    def _diverge(self, m: _Member, pcx: float, pcy: float) -> None:
        """Step 3/4: a divergent or vanished member waits for re-initialisation.

        ``divergence="keep"``: it coasts on its prediction with a decaying velocity;
        ``"report"``: its velocity is wrong information and is dropped, it stays where it
        was last tracked (its size is replaced at re-initialisation, see :meth:`_detect`).
        """
        H, W = self._shape
        if self.config.divergence == "report":
            m.vx = m.vy = 0.0
        else:
            m.cx = float(np.clip(pcx, 0, W - 1))
            m.cy = float(np.clip(pcy, 0, H - 1))
            m.vx *= 0.8
            m.vy *= 0.8
        m.density = 0.0
        m.missed += 1
        m.state = "coasting"

    def _track_appearance(
        self, m: _Member, pcx: float, pcy: float, occluded: bool,
        work: np.ndarray, coarse: np.ndarray, scale: int, frame: np.ndarray,
    ) -> None:
        """Steps 2-3 for a member with its own appearance model (masking kept: the windows
        claimed by earlier members are zeroed in its back-projection)."""
        c = self.config
        H, W = work.shape
        app = m.appearance
        ncx, ncy, nw, nh = app.locate(frame, pcx, pcy, m.w, tuple(self._claimed))
        box = _box(ncx, ncy, nw, nh, (H, W))
        area = box[2] * box[3]
        ok = (
            (app.last_ncc >= app.config.min_ncc or app.last_density >= c.min_density)
            and 4 <= area <= c.max_area_fraction * H * W
        )
        if ok:
            if not occluded:
                a = c.velocity_gain
                m.vx = (1 - a) * m.vx + a * (ncx - m.cx)
                m.vy = (1 - a) * m.vy + a * (ncy - m.cy)
            m.cx, m.cy, m.w, m.h = ncx, ncy, nw, nh
            m.density = max(0.0, app.last_ncc)
            m.missed = 0
            m.state = "occluded" if occluded else ("new" if m.age == 0 else "tracking")
            self._zero(work, coarse, box, scale)
        else:
            self._diverge(m, pcx, pcy)
        m.age += 1

    def _detect(self, coarse: np.ndarray, scale: int, work: np.ndarray, add_new: bool) -> None:
        c = self.config
        mask = (coarse >= c.detect_threshold).astype(np.uint8)
        n, _, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
        min_area = c.min_blob_area_px / (scale * scale)
        blobs = []  # (area [px], centre x, centre y, box) at full resolution
        for k in range(1, n):
            if stats[k, cv2.CC_STAT_AREA] < min_area:
                continue
            x, y, w, h = (int(v) * scale for v in stats[k, :4])
            area = int(stats[k, cv2.CC_STAT_AREA]) * scale * scale
            cx, cy = (float(v) * scale + scale / 2 for v in cents[k])
            blobs.append((area, cx, cy, (x, y, w, h)))
        blobs.sort(key=lambda b: -b[0])
        used = [False] * len(blobs)
        coasting = [m for m in self._members if m.state == "coasting"]
        # divergent members first: the nearest blob of plausible size within the gate
        for m in coasting:
            gate = c.gate_factor * float(np.hypot(m.w, m.h))
            best, best_d = -1, gate
            for k, (area, cx, cy, _) in enumerate(blobs):
                if used[k] or area < 0.25 * m.w * m.h:
                    continue
                d = float(np.hypot(cx - m.cx, cy - m.cy))
                if d < best_d:
                    best, best_d = k, d
            if best >= 0:
                used[best] = True
                _, cx, cy, blob_box = blobs[best]
                if c.divergence == "keep":
                    self._settle(m, _box(cx, cy, m.w, m.h, work.shape), work, keep_size=True)
                else:  # the report: the old position and size are wrong information
                    self._settle(m, blob_box, work, keep_size=False)
                m.state = "tracking"
                m.missed = 0
        if not add_new:
            return
        for k, (_, cx, cy, box) in enumerate(blobs):
            if used[k] or len(self._members) >= c.max_members:
                continue
            # a fragment near a coasting member is that member reappearing, not a new target
            if any(
                np.hypot(cx - m.cx, cy - m.cy) < c.gate_factor * np.hypot(m.w, m.h)
                for m in coasting
            ):
                continue
            m = _Member(self._next_id, len(self._members), 0, 0, 1, 1)
            self._next_id += 1
            self._settle(m, box, work, keep_size=False)
            self._members.append(m)

    def _settle(self, m: _Member, box: Box, work: np.ndarray, keep_size: bool) -> None:
        """(Re-)initialise ``m`` on ``box`` with one CamShift run on the residual map.

        A re-initialised member (``keep_size``) keeps its size and velocity; a new one takes
        CamShift's window and starts at rest.
        """
        x, y, w, h = box
        rot, win = cv2.CamShift(work, (x, y, max(w, 2), max(h, 2)), self._criteria)
        if win[2] > 0 and win[3] > 0:
            x, y, w, h = win
            m.angle = float(rot[2])
        m.cx, m.cy = x + w / 2, y + h / 2
        if keep_size:
            w, h = m.w, m.h
        else:
            m.vx = m.vy = 0.0
        m.w, m.h = float(max(w, 2)), float(max(h, 2))
        b = _box(m.cx, m.cy, m.w, m.h, work.shape)
        m.density = float(work[b[1] : b[1] + b[3], b[0] : b[0] + b[2]].mean()) / 255.0
        self._zero(work, self._coarse, b, self._scale)
