"""Readers for the face data layouts (read in place; nothing is copied).

- identities: ``DIR/<identity>/<image>`` (like ``orl_att``); images in *natural* sorted name
  order (``2.pgm`` before ``10.pgm``), so "the first half" of ORL is images 1-5.
- cmu_pose: ``DIR/<user>/<user>_<pose>_<expression>_<eyes>_2.pgm``.
- caltech: ``Faces_easy/image_NNNN.jpg`` (the face fills the centre: a fixed central crop is
  taken) and ``nonface/<class>/*.jpg``.
- sequence: ``DIR/*.jpg`` frames in sorted order plus a truth file whose line k is the
  ``x y w h`` box of frame k (tab, comma or space separated).
"""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np

from ntuhr_faces.errors import NoTrainingData

IMAGE_SUFFIXES = (".pgm", ".png", ".jpg", ".jpeg", ".bmp", ".gif", ".ppm", ".tif", ".tiff")
# central region of a Caltech Faces_easy photo that holds the face (fractions of w, h)
CALTECH_FACE_BOX = (0.24, 0.14, 0.76, 0.78)


def natural_key(name: str) -> list:
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def _images(folder: Path) -> list[Path]:
    return sorted(
        (p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
        key=lambda p: natural_key(p.name),
    )


def read_gray(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise NoTrainingData(f"cannot read image {path}")
    return img


def read_color(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise NoTrainingData(f"cannot read image {path}")
    return img


def load_identities(root: Path) -> dict[str, list[tuple[str, np.ndarray]]]:
    """identity -> [(file name, grey image)] in natural name order."""
    root = Path(root)
    if not root.is_dir():
        raise NoTrainingData(f"identities folder {root} does not exist")
    out = {}
    for d in sorted((p for p in root.iterdir() if p.is_dir()), key=lambda p: natural_key(p.name)):
        files = _images(d)
        if files:
            out[d.name] = [(f.name, read_gray(f)) for f in files]
    if not out:
        raise NoTrainingData(f"{root} holds no <identity>/<image> folders")
    return out


def load_cmu_pose(root: Path) -> list[tuple[str, str, np.ndarray]]:
    """[(user, pose, grey image)] from the cmu_pose layout, users and files sorted."""
    root = Path(root)
    if not root.is_dir():
        raise NoTrainingData(f"pose folder {root} does not exist")
    out = []
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        for f in _images(d):
            parts = f.stem.split("_")
            if len(parts) < 2:
                continue
            out.append((d.name, parts[1], read_gray(f)))
    if not out:
        raise NoTrainingData(f"{root} holds no <user>/<user>_<pose>_... images")
    return out


def caltech_face_crop(img: np.ndarray) -> np.ndarray:
    h, w = img.shape[:2]
    x0, y0, x1, y1 = CALTECH_FACE_BOX
    return img[int(y0 * h) : int(y1 * h), int(x0 * w) : int(x1 * w)]


def load_caltech_faces(root: Path) -> list[tuple[str, np.ndarray]]:
    """[(file name, BGR photo)] of Faces_easy in name order."""
    d = Path(root) / "Faces_easy"
    if not d.is_dir():
        raise NoTrainingData(f"{d} does not exist")
    return [(f.name, read_color(f)) for f in _images(d)]


def load_caltech_nonfaces(root: Path) -> dict[str, list[tuple[str, np.ndarray]]]:
    d = Path(root) / "nonface"
    if not d.is_dir():
        raise NoTrainingData(f"{d} does not exist")
    return {c.name: [(f.name, read_color(f)) for f in _images(c)] for c in sorted(d.iterdir()) if c.is_dir()}


def random_crops(
    images: list[np.ndarray], n: int, rng: np.random.Generator, min_frac: float = 0.2
) -> list[np.ndarray]:
    """``n`` random square-ish crops (side >= ``min_frac`` of the shorter side)."""
    out = []
    for k in range(n):
        img = images[k % len(images)]
        h, w = img.shape[:2]
        s = int(rng.uniform(min_frac, 0.9) * min(h, w))
        s = max(s, 8)
        ch = int(s * rng.uniform(1.0, 1.3))
        ch = min(ch, h)
        x = int(rng.integers(0, max(1, w - s + 1)))
        y = int(rng.integers(0, max(1, h - ch + 1)))
        out.append(img[y : y + ch, x : x + s])
    return out


def load_sequence(frames_dir: Path, truth_file: Path | None) -> tuple[list[Path], np.ndarray | None]:
    """Sorted frame paths and the (N, 4) truth boxes (None without a truth file)."""
    frames_dir = Path(frames_dir)
    if not frames_dir.is_dir():
        raise NoTrainingData(f"frames folder {frames_dir} does not exist")
    frames = _images(frames_dir)
    if not frames:
        raise NoTrainingData(f"{frames_dir} holds no images")
    if truth_file is None:
        return frames, None
    rows = []
    for k, line in enumerate(Path(truth_file).read_text().splitlines()):
        if not line.strip():
            continue
        try:
            vals = [float(v) for v in re.split(r"[\s,]+", line.strip())]
        except ValueError:
            raise ValueError(f"{truth_file}:{k + 1}: expected 'x y w h', got {line!r}") from None
        if len(vals) != 4:
            raise ValueError(f"{truth_file}:{k + 1}: expected 'x y w h', got {line!r}")
        rows.append(vals)
    return frames, np.asarray(rows, dtype=float)


def load_otb(folder: Path) -> tuple[list[Path], np.ndarray]:
    """An OTB sequence folder: ``img/*.jpg`` in sorted order and ``groundtruth_rect.txt``
    (line k: ``x y w h`` of the k-th image, comma, tab or space separated).

    Raises :class:`NoTrainingData` (a missing folder, image or truth file) or ``ValueError``
    (a malformed line, a box that is not finite with positive size) naming the problem.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise NoTrainingData(f"sequence folder {folder} does not exist")
    truth_file = folder / "groundtruth_rect.txt"
    if not (folder / "img").is_dir():
        raise NoTrainingData(f"{folder} has no img/ folder (OTB layout: img/*.jpg, groundtruth_rect.txt)")
    if not truth_file.is_file():
        raise NoTrainingData(f"{folder} has no groundtruth_rect.txt")
    paths, truth = load_sequence(folder / "img", truth_file)
    if truth is None or len(truth) == 0:
        raise ValueError(f"{truth_file} holds no boxes")
    bad = np.flatnonzero(~np.all(np.isfinite(truth), axis=1) | (truth[:, 2] <= 0) | (truth[:, 3] <= 0))
    if bad.size:
        raise ValueError(f"{truth_file}:{bad[0] + 1}: box {truth[bad[0]].tolist()} must be finite with positive size")
    return paths, truth


def jitter(img: np.ndarray, rng: np.random.Generator, n: int, min_scale: float = 0.7) -> list[np.ndarray]:
    """``n`` random sub-crops of ``img`` with sides in [min_scale, 1] of the image's.

    Used to make the face and pose stages insensitive to how tightly a crop frames the head
    (CMU frames head and shoulders, ORL the face, the face-mask rule the skin region).
    """
    h, w = img.shape[:2]
    out = []
    for _ in range(n):
        s = rng.uniform(min_scale, 1.0)
        cw, ch = max(4, int(s * w)), max(4, int(s * h))
        x = int(rng.integers(0, w - cw + 1))
        y = int(rng.integers(0, h - ch + 1))
        out.append(img[y : y + ch, x : x + cw])
    return out


def framings(img: np.ndarray, scale: float = 0.85) -> list[np.ndarray]:
    """Five fixed sub-crops of side ``scale``: centre and the four corners (deterministic jitter)."""
    if not (0.0 < scale <= 1.0):
        raise ValueError(f"framing scale {scale} must lie in (0, 1]")
    h, w = img.shape[:2]
    cw, ch = max(4, int(scale * w)), max(4, int(scale * h))
    out = []
    for fx, fy in ((0.5, 0.5), (0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)):
        x, y = int(fx * (w - cw)), int(fy * (h - ch))
        out.append(img[y : y + ch, x : x + cw])
    return out
