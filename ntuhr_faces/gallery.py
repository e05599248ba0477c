"""A gallery: the people the faces node knows from the start, enrolled from photos.

Entries (the node's ``gallery`` parameter, ``ntuhr faces gallery``), one string each:

* ``DIR``: every sub-folder ``DIR/<name>/`` holds photos of one person, named by the folder;
* ``name=PATH``: photos of ``name``. PATH is a folder of images, one image file, or a pattern
  with shell wildcards (``*``, ``?``, ``[0-9]``) and numbered ranges ``{0215..0238}``
  (zero-padded as written). Several entries may name the same person.

Paths may start with ``~`` or with ``data://`` (inside ``$NTUHR_DATA``, see
:mod:`ntuhr_bringup.datapath`). A ``data://`` entry that matches no image is skipped and
reported in :attr:`Gallery.absent` (the shared data are optional); any other entry that
matches no image is an error (:class:`~ntuhr_faces.errors.GalleryError`).

A photo shows one person whose face is its largest skin region (a portrait, a passport
photo, a face crop in colour). The face is cut out of it the way the node cuts faces out of
camera frames (:func:`ntuhr_faces.pipeline.photo_face_crop`: skin probability, CamShift,
the face-mask rule, the better-scoring of the two framings, the grey crop) and kept when
the face stage accepts it (score above the pipeline's ``face_threshold``); grey images are
taken as face crops as they are. Everyone is then enrolled at once
(:meth:`ntuhr_faces.face_model.FaceModel.enrol_gallery`), replacing people of the same names.
"""

from __future__ import annotations

import glob
import hashlib
import json
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ntuhr_bringup.datapath import is_data_uri, resolve_data_uri
from ntuhr_faces.classifiers import check_identity_name
from ntuhr_faces.datasets import IMAGE_SUFFIXES, _images, natural_key
from ntuhr_faces.errors import GalleryError, TrainingError
from ntuhr_faces.face_model import FORMAT_VERSION, FaceModel, cache_dir
from ntuhr_faces.pipeline import PipelineConfig, photo_face_crop

#: bump when the way photos become crops changes: cached gallery models are then rebuilt
GALLERY_VERSION = 1
_RANGE = re.compile(r"\{(\d+)\.\.(\d+)\}")
_WILDCARD = re.compile(r"[*?\[]")


@dataclass(frozen=True)
class GalleryPerson:
    """One person of a gallery and the photos they are enrolled from (sorted, unique)."""

    name: str
    photos: tuple[Path, ...]


@dataclass(frozen=True)
class Gallery:
    """The people of a gallery; ``absent``: ``data://`` entries whose data are missing."""

    people: tuple[GalleryPerson, ...] = ()
    absent: tuple[str, ...] = ()

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.people]

    def fingerprint(self) -> list:
        """(name, [(photo, size, mtime_ns)]) per person: what a cached enrolment depends on."""
        out = []
        for p in self.people:
            files = []
            for f in p.photos:
                st = f.stat()
                files.append((str(f), st.st_size, st.st_mtime_ns))
            out.append((p.name, files))
        return out


@dataclass(frozen=True)
class GalleryReport:
    """What an enrolment did: per name the photos used and those without an accepted face."""

    used: dict[str, list[str]] = field(default_factory=dict)
    rejected: dict[str, list[str]] = field(default_factory=dict)
    seconds: float = 0.0

    def summary(self) -> str:
        parts = []
        for name in sorted(set(self.used) | set(self.rejected)):
            n_used, n_all = len(self.used.get(name, [])), len(self.used.get(name, [])) + len(self.rejected.get(name, []))
            parts.append(f"{name} ({n_used} of {n_all} photos)")
        return ", ".join(parts) or "nobody"

    def to_dict(self) -> dict:
        return {"used": self.used, "rejected": self.rejected, "seconds": round(self.seconds, 2)}


def expand_ranges(pattern: str) -> list[str]:
    """``a{08..11}b`` -> ``["a08b", "a09b", "a10b", "a11b"]`` (every range, left to right)."""
    m = _RANGE.search(pattern)
    if m is None:
        return [pattern]
    lo_s, hi_s = m.group(1), m.group(2)
    lo, hi = int(lo_s), int(hi_s)
    if hi < lo:
        raise GalleryError(f"range {m.group(0)} in {pattern!r} runs backwards")
    if hi - lo > 100000:
        raise GalleryError(f"range {m.group(0)} in {pattern!r} is too long")
    padded = (len(lo_s) > 1 and lo_s.startswith("0")) or (len(hi_s) > 1 and hi_s.startswith("0"))
    width = max(len(lo_s), len(hi_s)) if padded else 0
    out = []
    for k in range(lo, hi + 1):
        out += expand_ranges(pattern[: m.start()] + str(k).zfill(width) + pattern[m.end() :])
    return out


def _is_image(p: Path) -> bool:
    return p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES


def match_photos(path: str) -> list[Path]:
    """Image files named by a (resolved) folder, file or pattern; [] when nothing matches."""
    found: list[Path] = []
    for pat in expand_ranges(path):
        if _WILDCARD.search(pat):
            found += [p for p in map(Path, glob.glob(pat)) if _is_image(p)]
        else:
            p = Path(pat)
            if p.is_dir():
                found += _images(p)
            elif _is_image(p):
                found.append(p)
    unique = {p.resolve(): p for p in found}
    return sorted(unique.values(), key=lambda p: (natural_key(str(p.parent)), natural_key(p.name)))


def parse_gallery(entries: Sequence[str]) -> Gallery:
    """The people named by gallery entries (see the module docstring); '' entries are ignored.

    Raises GalleryError for a bad name or an entry (not ``data://``) that matches no image.
    """
    photos: dict[str, list[Path]] = {}
    absent: list[str] = []
    for raw in entries:
        entry = str(raw).strip()
        if not entry:
            continue
        optional = False
        if "=" in entry:
            name, _, path = (s.strip() for s in entry.partition("="))
            try:
                check_identity_name(name)
            except TrainingError as exc:
                raise GalleryError(f"gallery entry {entry!r}: {exc}") from None
            optional = is_data_uri(path)
            found = match_photos(resolve_data_uri(path))
            if not found:
                if optional:
                    absent.append(entry)
                    continue
                raise GalleryError(f"gallery entry {entry!r}: {resolve_data_uri(path)} names no image")
            photos.setdefault(name, []).extend(found)
            continue
        optional = is_data_uri(entry)
        root = Path(resolve_data_uri(entry))
        if not root.is_dir():
            if optional:
                absent.append(entry)
                continue
            raise GalleryError(f"gallery folder {root} does not exist (expected DIR/<name>/<photos> or name=PATH)")
        people = [d for d in sorted(root.iterdir(), key=lambda p: natural_key(p.name)) if d.is_dir() and _images(d)]
        if not people:
            if optional:
                absent.append(entry)
                continue
            raise GalleryError(f"gallery folder {root} holds no <name>/<photos> folders")
        for d in people:
            try:
                check_identity_name(d.name)
            except TrainingError as exc:
                raise GalleryError(f"gallery folder {d}: {exc}") from None
            photos.setdefault(d.name, []).extend(_images(d))
    people = []
    for name, files in photos.items():
        unique = {p.resolve(): p for p in files}
        people.append(GalleryPerson(name, tuple(unique.values())))
    return Gallery(tuple(people), tuple(absent))


def _read(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise GalleryError(f"cannot read photo {path}")
    if img.dtype != np.uint8:  # 16-bit PNG and the like
        img = cv2.convertScaleAbs(img, alpha=255.0 / max(1.0, float(img.max())))
    if img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    return img


def person_crops(
    model: FaceModel, person: GalleryPerson, config: PipelineConfig | None = None
) -> tuple[list[np.ndarray], list[str], list[str]]:
    """(grey face crops, photos used, photos without an accepted face) of one person."""
    c = config or PipelineConfig()
    crops, used, rejected = [], [], []
    for path in person.photos:
        img = _read(path)
        grey = img.ndim == 2 or bool(np.all(img[..., 0] == img[..., 1]) and np.all(img[..., 1] == img[..., 2]))
        if grey:  # no colour to find skin in: the image is taken as a face crop
            crop = img if img.ndim == 2 else img[..., 0]
            crops.append(np.ascontiguousarray(crop))
            used.append(path.name)
            continue
        got = photo_face_crop(model, img, c)
        if got is None or got[1] <= c.face_threshold:
            rejected.append(path.name)
            continue
        crops.append(got[0])
        used.append(path.name)
    return crops, used, rejected


def enrol_gallery(
    model: FaceModel,
    gallery: Gallery,
    rng: np.random.Generator,
    config: PipelineConfig | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> GalleryReport:
    """Enrol everyone of ``gallery`` into ``model`` (in place); returns what was used.

    A person none of whose photos gives an accepted face is not enrolled (reported in
    ``rejected``); ``should_stop`` is asked between photos' people and before enrolling
    (True: nothing is enrolled, TrainingError is raised).
    """
    t0 = time.perf_counter()
    crops_by_name: dict[str, list[np.ndarray]] = {}
    used: dict[str, list[str]] = {}
    rejected: dict[str, list[str]] = {}
    for person in gallery.people:
        if should_stop is not None and should_stop():
            raise TrainingError("gallery enrolment stopped")
        crops, ok, bad = person_crops(model, person, config)
        if bad:
            rejected[person.name] = bad
        if crops:
            crops_by_name[person.name] = crops
            used[person.name] = ok
    if should_stop is not None and should_stop():
        raise TrainingError("gallery enrolment stopped")
    if crops_by_name:
        model.enrol_gallery(crops_by_name, rng)
    report = GalleryReport(used, rejected, time.perf_counter() - t0)
    model.provenance["gallery"] = report.to_dict()
    return report


def cached_model_path(base_model: Path, gallery: Gallery) -> Path:
    """Where the base model enrolled with ``gallery`` is cached
    (``<cache>/gallery-<key>.model``; the key changes with the base model's file, the
    photos' paths, sizes and times, and the code's versions)."""
    base_model = Path(base_model)
    st = base_model.stat()
    key = {
        "gallery_version": GALLERY_VERSION,
        "format_version": FORMAT_VERSION,
        "base": [str(base_model.resolve()), st.st_size, st.st_mtime_ns],
        "people": gallery.fingerprint(),
    }
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
    return cache_dir() / f"gallery-{digest}.model"


def prune_cache(keep: int = 4) -> None:
    """Remove all but the ``keep`` most recently written cached gallery models."""
    files = sorted(cache_dir().glob("gallery-*.model"), key=lambda p: p.stat().st_mtime, reverse=True)
    for p in files[keep:]:
        p.unlink(missing_ok=True)
