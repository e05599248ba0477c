"""Generated test data: skin-coloured moving blobs and synthetic "faces" with identities.

Used by the unit and node tests and by the fps benchmark; nothing here comes from a real
data set.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np


def skin_bgr(y: int = 150) -> tuple[int, int, int]:
    """A BGR colour whose chrominance sits on the default skin prior's mean."""
    from ntuhr_faces.skin import DEFAULT_MEAN_CBCR

    cb, cr = DEFAULT_MEAN_CBCR
    ycrcb = np.uint8([[[y, int(round(cr)), int(round(cb))]]])
    b, g, r = cv2.cvtColor(ycrcb, cv2.COLOR_YCrCb2BGR)[0, 0]
    return int(b), int(g), int(r)


def render_blobs(
    shape: tuple[int, int],
    centres: Sequence[tuple[float, float]],
    rng: np.random.Generator,
    axes: tuple[int, int] = (14, 18),
    noise: float = 4.0,
    background: tuple[int, int, int] = (120, 110, 100),
) -> np.ndarray:
    """(H, W, 3) uint8 BGR frame: skin ellipses at ``centres`` on a low-saturation background."""
    H, W = shape
    img = np.empty((H, W, 3), np.uint8)
    img[:] = background
    colour = skin_bgr()
    for cx, cy in centres:
        cv2.ellipse(img, (int(round(cx)), int(round(cy))), axes, 0, 0, 360, colour, -1)
    if noise > 0:
        n = rng.normal(0.0, noise, img.shape)
        img = np.clip(img.astype(np.float32) + n, 0, 255).astype(np.uint8)
    return img


def synthetic_face(identity: int, rng: np.random.Generator, size: tuple[int, int] = (46, 56), view: str = "straight") -> np.ndarray:
    """(h, w) uint8 grey "face" of a given identity: a head with eyes, brows, nose, mouth.

    Each identity has its own feature geometry and contrast (drawn from a generator seeded
    by the identity); each sample adds pose jitter, lighting and noise. ``view`` "left" or
    "right" shifts the features sideways (a turned head), "up" upwards.
    """
    w, h = size
    p = np.random.default_rng(1000 + identity)
    eye_y = p.uniform(0.36, 0.46)
    eye_dx = p.uniform(0.14, 0.24)
    eye_r = p.uniform(0.04, 0.08)
    brow = p.uniform(0.05, 0.11)
    nose_len = p.uniform(0.1, 0.2)
    mouth_y = p.uniform(0.68, 0.8)
    mouth_w = p.uniform(0.12, 0.26)
    skin = p.uniform(140, 200)
    hair = p.uniform(20, 90)
    hair_h = p.uniform(0.08, 0.25)
    shift = {"left": -0.12, "right": 0.12}.get(view, 0.0)
    lift = -0.08 if view == "up" else 0.0
    img = np.full((h, w), 40, np.float32)
    jx = rng.normal(0, 0.015) + shift
    jy = rng.normal(0, 0.015) + lift
    cx, cy = w * (0.5 + jx / 3), h * (0.52 + jy / 3)
    cv2.ellipse(img, (int(cx), int(cy)), (int(w * 0.4), int(h * 0.45)), 0, 0, 360, skin, -1)
    cv2.ellipse(img, (int(cx), int(cy - h * 0.3)), (int(w * 0.42), int(h * hair_h)), 0, 180, 360, hair, -1)
    fx = w * (0.5 + jx)
    for sgn in (-1, 1):
        ex, ey = fx + sgn * eye_dx * w, h * (eye_y + jy)
        cv2.circle(img, (int(ex), int(ey)), max(1, int(eye_r * w)), 30, -1)
        cv2.line(img, (int(ex - 0.08 * w), int(ey - brow * h)), (int(ex + 0.08 * w), int(ey - brow * h)), 50, 2)
    ny = h * (eye_y + jy + 0.05)
    cv2.line(img, (int(fx), int(ny)), (int(fx), int(ny + nose_len * h)), skin - 50, 2)
    my = h * (mouth_y + jy)
    cv2.line(img, (int(fx - mouth_w * w), int(my)), (int(fx + mouth_w * w), int(my)), 60, 2)
    img *= rng.uniform(0.85, 1.15)  # lighting
    img += rng.normal(0, 6, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def nonface_crop(rng: np.random.Generator, size: tuple[int, int] = (46, 56)) -> np.ndarray:
    """A grey non-face: smooth random texture with bars and blobs."""
    w, h = size
    img = cv2.resize(rng.uniform(0, 255, (6, 5)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)
    for _ in range(int(rng.integers(1, 4))):
        x0, y0 = int(rng.integers(0, w)), int(rng.integers(0, h))
        x1, y1 = int(rng.integers(0, w)), int(rng.integers(0, h))
        cv2.line(img, (x0, y0), (x1, y1), float(rng.uniform(0, 255)), int(rng.integers(1, 5)))
    img += rng.normal(0, 6, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


VIEWS = ("straight", "left", "right", "up")


def paste_face(frame_bgr: np.ndarray, face_gray: np.ndarray, x: int, y: int) -> np.ndarray:
    """Paste a grey synthetic face into a BGR frame with skin chrominance (in place)."""
    from ntuhr_faces.skin import DEFAULT_MEAN_CBCR

    h, w = face_gray.shape
    cb, cr = DEFAULT_MEAN_CBCR
    ycrcb = np.empty((h, w, 3), np.uint8)
    ycrcb[..., 0] = face_gray
    ycrcb[..., 1] = int(round(cr))
    ycrcb[..., 2] = int(round(cb))
    patch = cv2.cvtColor(ycrcb, cv2.COLOR_YCrCb2BGR)
    head = face_gray > 60  # the dark surround stays background
    region = frame_bgr[y : y + h, x : x + w]
    region[head] = patch[head]
    return frame_bgr


def synthetic_model(rng: np.random.Generator, n_train: int = 60, kind: str = "default"):
    """A small :class:`~ntuhr_faces.face_model.FaceModel` of ``kind`` (the stages of
    :func:`~ntuhr_faces.face_model.train_from_data`) trained on generated data only.

    Face / non-face on synthetic faces vs textures, pose on the four synthetic views, a
    skin model fitted to the synthetic skin colour, strangers = identities 100..109; nobody
    enrolled.
    """
    from ntuhr_faces.classifiers import FaceDetector, PoseClassifier, report_face_config
    from ntuhr_faces.face_model import CMU_MIRROR, FaceModel, identity_bank
    from ntuhr_faces.skin import SkinModel

    faces = [synthetic_face(int(rng.integers(100, 110)), rng, view=VIEWS[k % 4]) for k in range(n_train)]
    nonfaces = [nonface_crop(rng) for _ in range(n_train)]
    # plain skin regions (hands, arms): featureless skin blobs, framed as a tracker would
    for _ in range(n_train):
        ax = (int(rng.integers(10, 20)), int(rng.integers(12, 26)))
        blob = cv2.cvtColor(render_blobs((80, 80), [(40, 40)], rng, axes=ax), cv2.COLOR_BGR2GRAY)
        m = rng.uniform(0.8, 1.3)
        x0, y0 = int(max(0, 40 - m * ax[0])), int(max(0, 40 - m * ax[1]))
        nonfaces.append(blob[y0 : 80 - y0, x0 : 80 - x0])
    from ntuhr_faces.datasets import jitter

    framed = faces + [j for f in faces for j in jitter(f, rng, 2, 0.6)]  # any framing of a head
    face = FaceDetector(report_face_config() if kind == "report" else None).fit(framed, nonfaces, rng)
    views = [VIEWS[k % 4] for k in range(n_train)]
    pose = PoseClassifier(VIEWS, mirror=CMU_MIRROR).fit(faces, views, rng)
    bank = identity_bank(kind, VIEWS)
    strangers: dict[str, list[np.ndarray]] = {}
    for f, v in zip(faces, views, strict=True):
        strangers.setdefault(v, []).append(f)
    bank.set_strangers(strangers, rng)
    px = np.array([skin_bgr(y) for y in range(110, 200, 5)], np.uint8)
    # camera noise of about 4 levels per channel, as render_blobs draws it
    px = np.clip(px[rng.integers(0, len(px), 400)] + rng.normal(0, 5, (400, 3)), 0, 255)
    skin = SkinModel.fit(px.astype(np.uint8))
    return FaceModel(skin, face, pose, bank, {"trained_on": {"synthetic": n_train, "kind": kind}})


SKIN_BGR = (122, 138, 184)


def face_video(
    n: int = 40, grey: bool = False, seed: int = 0, size: tuple[int, int] = (160, 120)
) -> tuple[list[np.ndarray], np.ndarray]:
    """A textured face (hair, eyes, mouth) that moves right and grows by 1 % a frame, beside a
    skin-coloured hand that stays put, on a noisy background: ``n`` (H, W, 3) uint8 BGR frames
    and the (n, 4) true boxes (x, y, w, h) [px] of the head. ``grey``: all channels equal."""
    rng = np.random.default_rng(seed)
    W, H = size
    frames, truth = [], []
    for k in range(n):
        img = rng.integers(60, 110, (H, W, 3)).astype(np.uint8)
        cv2.ellipse(img, (int(0.78 * W), int(0.67 * H)), (11, 14), 0, 0, 360, SKIN_BGR, -1)  # the hand
        s = 1.0 + 0.01 * k
        cx, cy, a, b = 35 + 1.5 * k, 55, 12 * s, 15 * s
        cv2.ellipse(img, (int(cx), int(cy)), (int(a + 3), int(b + 3)), 0, 0, 360, (30, 30, 40), -1)  # hair
        cv2.ellipse(img, (int(cx), int(cy + 2)), (int(a), int(b)), 0, 0, 360, SKIN_BGR, -1)
        for ex in (-0.4, 0.4):  # eyes and mouth: structure for a grey template
            cv2.circle(img, (int(cx + ex * a), int(cy - 0.2 * b)), max(1, int(0.15 * a)), (40, 40, 40), -1)
        cv2.line(img, (int(cx - 0.3 * a), int(cy + 0.5 * b)), (int(cx + 0.3 * a), int(cy + 0.5 * b)), (60, 60, 120), 2)
        if grey:
            img = cv2.cvtColor(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
        frames.append(img)
        truth.append((cx - a - 3, cy - b - 3, 2 * a + 6, 2 * b + 6))
    return frames, np.asarray(truth)
