"""The face model file: skin model + face/non-face + pose + identity bank, with provenance.

File format (``FORMAT_VERSION``): the magic line ``NTUHR-FACES-MODEL``, one JSON header line
(format version, creation time, library versions, what it was trained on), then the classifier
state as a `skops <https://skops.readthedocs.io>`_ archive (arrays and JSON in a zip, no
pickle). The header is checked first, so a file of another format version (version 1 was a
pickle) is rejected with a message naming both versions. Loading runs no code from the file:
the archive may name only classes of ``ntuhr_faces``, scikit-learn and numpy (each checked by
name *before* anything is imported or built); a file naming any other type or function is
rejected as planted or forged.

Default model: :func:`default_model` loads ``$NTUHR_FACES_MODEL`` if set, else the cache
``~/.cache/ntuhr/faces/default-v<FORMAT_VERSION>.model`` (``$XDG_CACHE_HOME`` respected); when
neither exists, or the cached file is rejected, it trains one from the shared data
(``$NTUHR_DATA/faces``, about a minute) and caches it. The cache folder is created 0700; one
that belongs to another user is refused, and a cached file that is not the user's own is
retrained. With no data at all it raises :class:`NoTrainingData`, and the node runs
tracking-only. Nothing trained on the data is committed to the repository.

Report-kind model (``default_model(kind="report")``, the faces node's ``model_path: report``,
set by ``ntuhr bringup --config report``): the report's stages (section 4.4) trained from the
same data and cached beside the default one as ``report-v<FORMAT_VERSION>.model``, with the
same owner checks (see :func:`train_from_data`).
"""

from __future__ import annotations

import io
import json
import os
import platform
import stat
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ntuhr_faces import datasets
from ntuhr_faces.classifiers import (
    UNKNOWN,
    FaceDetector,
    IdentityBank,
    PoseClassifier,
    check_identity_name,
    report_face_config,
    report_identity_config,
)
from ntuhr_faces.detector_training import (
    DetectorTraining,
    face_backgrounds,
    face_photo_crops,
    train_face_detector,
)
from ntuhr_faces.errors import ModelFormatError, NoTrainingData, TrainingError
from ntuhr_faces.identify import IdentifierConfig
from ntuhr_faces.skin import SkinModel

MAGIC = b"NTUHR-FACES-MODEL\n"
# 3: the identity bank holds a closed-set identifier and its crops; the face stage is
# trained with mirrors and mined hard negatives (a version-2 cache is retrained)
FORMAT_VERSION = 3
#: the model kinds :func:`train_from_data` builds (see its docstring)
KINDS = ("default", "report")
#: the only modules whose classes a model file may name (checked before any import)
_TRUSTED_MODULES = ("ntuhr_faces.", "sklearn.", "numpy.")
CMU_VIEWS = ("straight", "left", "right", "up")
SKIN_FIT_WEIGHT = 0.3
CMU_MIRROR = {"left": "right", "right": "left", "straight": "straight", "up": "up"}


@dataclass(frozen=True)
class FaceResult:
    """The classifier stages' answer for one crop."""

    is_face: bool
    face_score: float
    view: str
    identity: str
    confidence: float


@dataclass
class FaceModel:
    """Everything the /faces pipeline needs besides the tracker."""

    skin: SkinModel
    face: FaceDetector | None
    pose: PoseClassifier | None
    identities: IdentityBank | None
    provenance: dict = field(default_factory=dict)

    @property
    def views(self) -> tuple[str, ...]:
        return self.pose.views if self.pose is not None else ("unknown",)

    def classify(
        self, crops: Sequence[np.ndarray], face_scores: Sequence[float] | None = None
    ) -> list[FaceResult]:
        """Face test, pose view and identity of each grey (or BGR) crop.

        ``face_scores``: decision values already computed for these crops (not recomputed).
        """
        n = len(crops)
        if n == 0:
            return []
        if face_scores is not None:
            scores = np.asarray(face_scores, dtype=float)
        else:
            scores = self.face.score(crops) if self.face is not None else np.full(n, np.inf)
        is_face = scores > (self.face.threshold if self.face is not None else -np.inf)
        views = self.pose.predict(crops) if self.pose is not None else ["unknown"] * n
        recs = None
        if self.identities is not None:
            idx = [i for i in range(n) if is_face[i]]
            if idx:
                got = self.identities.recognise([crops[i] for i in idx], [views[i] for i in idx])
                recs = dict(zip(idx, got, strict=True))
        out = []
        for i in range(n):
            r = recs.get(i) if recs else None
            out.append(
                FaceResult(
                    bool(is_face[i]),
                    float(scores[i]) if np.isfinite(scores[i]) else 0.0,
                    views[i],
                    r.identity if r is not None else UNKNOWN,
                    float(r.confidence) if r is not None else 0.0,
                )
            )
        return out

    def enrol(self, name: str, crops: Sequence[np.ndarray], rng: np.random.Generator) -> list[str]:
        """Enrol one person (views from the pose stage); returns the views used."""
        if self.identities is None:
            raise TrainingError("this model has no identity stage")
        views = self.pose.predict(crops) if self.pose is not None else ["unknown"] * len(crops)
        self.identities.enrol(name, crops, views, rng)
        self.provenance.setdefault("enrolled", []).append(
            {"name": name, "crops": len(crops), "time": _now()}
        )
        return views

    def enrol_gallery(
        self, crops_by_name: Mapping[str, Sequence[np.ndarray]], rng: np.random.Generator
    ) -> dict[str, list[str]]:
        """Enrol several people at once (views from the pose stage); returns each one's views.

        People already enrolled under one of these names are replaced (the gallery is the
        truth for its names); each view's face space is refitted to its gallery and the
        strangers (:meth:`IdentityBank.enrol_many`).
        """
        if self.identities is None:
            raise TrainingError("this model has no identity stage")
        for name, crops in crops_by_name.items():
            check_identity_name(name)
            if len(crops) == 0:
                raise TrainingError(f"no face crops to enrol {name!r} from")
        for name in crops_by_name:
            if name in self.identities.names:
                self.identities.forget(name, rng)
        gallery = {}
        for name, crops in crops_by_name.items():
            views = self.pose.predict(list(crops)) if self.pose is not None else ["unknown"] * len(crops)
            gallery[name] = (list(crops), views)
        self.identities.enrol_many(gallery, rng)
        for name, (crops, _) in gallery.items():
            self.provenance.setdefault("enrolled", []).append(
                {"name": name, "crops": len(crops), "time": _now(), "from": "gallery"}
            )
        return {name: views for name, (_, views) in gallery.items()}

    # -- persistence ------------------------------------------------------------------
    def save(self, path: Path | str) -> Path:
        import skops.io as sio

        path = Path(path)
        if path.parent == cache_dir():
            private_cache_dir()
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
        header = {
            "format_version": FORMAT_VERSION,
            "created": self.provenance.get("created", _now()),
            "saved": _now(),
            "versions": _versions(),
            "trained_on": self.provenance.get("trained_on", {}),
            "views": list(self.views),
            "identities": self.identities.names if self.identities is not None else [],
        }
        payload = {
            "skin": self.skin.to_dict(),
            "face": self.face,
            "pose": self.pose,
            "identities": self.identities.state() if self.identities is not None else None,
            "provenance": self.provenance,
        }
        buf = io.BytesIO()
        buf.write(MAGIC)
        buf.write(json.dumps(header, sort_keys=True).encode() + b"\n")
        buf.write(sio.dumps(payload))
        tmp = path.with_suffix(path.suffix + ".tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(buf.getvalue())
        tmp.replace(path)  # atomic: a crash never leaves half a model
        return path

    @classmethod
    def load(cls, path: Path | str) -> FaceModel:
        """Read a model file without running anything from it (ModelFormatError if it is not
        a compatible, well-formed model)."""
        path = Path(path)
        if not path.is_file():
            raise ModelFormatError(f"model file {path} does not exist")
        header = read_header(path)
        with path.open("rb") as f:
            f.readline()
            f.readline()
            blob = f.read()
        payload = _load_payload(path, blob)
        try:
            ids = payload["identities"]
            model = cls(
                SkinModel.from_dict(payload["skin"]),
                payload["face"],
                payload["pose"],
                IdentityBank.from_state(ids) if ids is not None else None,
                dict(payload["provenance"]),
            )
        except (KeyError, ValueError, TypeError, AttributeError) as exc:
            raise ModelFormatError(
                f"model file {path} (format {FORMAT_VERSION}) has an unexpected layout ({exc!r}): "
                f"retrain it with `ntuhr faces train --out {path}`"
            ) from None
        model.provenance["header"] = header
        return model


def _trusted_type(name: str) -> bool:
    """``name`` (``module.Class``) is a class of a trusted module. The module is imported only
    after its name passed the check (an import runs the module's code)."""
    import importlib

    if not name.startswith(_TRUSTED_MODULES):
        return False
    module, _, attr = name.rpartition(".")
    try:
        obj = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError):
        return False
    return isinstance(obj, type)  # a class; never a function, a method or a module


def _load_payload(path: Path, blob: bytes) -> dict:
    import skops.io as sio

    try:
        types = sio.get_untrusted_types(data=blob)
    except Exception as exc:  # not a skops archive: corrupt, truncated, or another format
        raise ModelFormatError(f"model file {path} cannot be read: {exc}") from None
    bad = [t for t in types if not _trusted_type(t)]
    if bad:
        raise ModelFormatError(
            f"model file {path} names {bad[0]!r}, which no face model holds: refusing to load it "
            f"(a planted or forged file?); retrain with `ntuhr faces train --out {path}`"
        )
    try:
        payload = sio.loads(blob, trusted=types)
    except Exception as exc:
        raise ModelFormatError(f"model file {path} cannot be read: {exc}") from None
    if not isinstance(payload, dict):
        raise ModelFormatError(f"model file {path} holds a {type(payload).__name__}, not a model")
    return payload


def read_header(path: Path | str) -> dict:
    """The JSON header of a model file; ModelFormatError if it is not a compatible model."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            magic = f.readline()
            line = f.readline()
    except OSError as exc:
        raise ModelFormatError(f"model file {path} cannot be opened: {exc}") from None
    if magic != MAGIC:
        raise ModelFormatError(f"{path} is not an ntuhr faces model (bad magic line)")
    try:
        header = json.loads(line)
    except ValueError:
        raise ModelFormatError(f"{path}: the model header is not valid JSON") from None
    version = header.get("format_version")
    if version != FORMAT_VERSION:
        raise ModelFormatError(
            f"{path} has model format version {version}, this ntuhr reads version "
            f"{FORMAT_VERSION}: retrain it with `ntuhr faces train --out {path}`"
        )
    return header


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def _versions() -> dict:
    import cv2
    import sklearn

    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "sklearn": sklearn.__version__,
        "opencv": cv2.__version__,
    }


# -- training from the shared data ---------------------------------------------------------
def skin_samples(photos: Sequence[np.ndarray]) -> np.ndarray:
    """(N, 3) BGR pixels from the inner face region (cheeks, nose) of face photos."""
    px = []
    for img in photos:
        h, w = img.shape[:2]
        # inner third of the Caltech face box: skin, not hair/background
        x0, y0, x1, y1 = datasets.CALTECH_FACE_BOX
        cx0, cx1 = int((x0 + (x1 - x0) / 3) * w), int((x1 - (x1 - x0) / 3) * w)
        cy0, cy1 = int((y0 + (y1 - y0) / 3) * h), int((y1 - (y1 - y0) / 4) * h)
        px.append(img[cy0:cy1:2, cx0:cx1:2].reshape(-1, 3))
    return np.concatenate(px)


def pose_training_set(
    items: Sequence[tuple[str, str, np.ndarray]], framing: float | None = 0.85
) -> tuple[list[np.ndarray], list[str]]:
    """Crops and view labels from (user, view, image) items, each also framed five ways.

    The extra framings (centre and corners at ``framing`` of the size) make the pose stage
    insensitive to how tightly a crop frames the head (CMU frames head and shoulders).
    """
    crops, labels = [], []
    for _, view, g in items:
        for c in [g, *(datasets.framings(g, framing) if framing else [])]:
            crops.append(c)
            labels.append(view)
    return crops, labels


def identity_bank(kind: str = "default", views: Sequence[str] = CMU_VIEWS) -> IdentityBank:
    """An empty identity stage of ``kind`` (see :func:`train_from_data`)."""
    _check_kind(kind)
    if kind == "report":
        return IdentityBank(views, config=report_identity_config(),
                            identifier=IdentifierConfig(stage=report_identity_config()))
    return IdentityBank(views)


def train_from_data(
    faces_root: Path,
    rng: np.random.Generator,
    pose_subjects: int | None = 8,
    caltech_train: int = 200,
    nonface_per_image: int = 8,
    pose_framing: float | None = 0.85,
    log=None,
    kind: str = "default",
    training: DetectorTraining | None = None,
) -> FaceModel:
    """Train a model of ``kind`` from ``faces_root`` (the layout of ``shared/data/faces``).

    Uses: skin and face positives from Caltech ``Faces_easy`` images 1..``caltech_train``;
    negatives from random crops of the first half of every Caltech non-face class and of
    the face photos' backgrounds, with mined hard negatives (``training``, see
    :mod:`ntuhr_faces.detector_training`); pose from the first ``pose_subjects`` CMU users
    (None: all), each image also framed five ways at ``pose_framing`` of its size (None: not
    at all); strangers for identity rejection from the same CMU users. ORL is not used, so
    ``ntuhr faces eval --identities orl_att`` measures people the model never saw.

    ``kind``: "default" (HOG + PCA + SVM face / non-face; identity eigenfaces, named by the
    cross-validated closed-set identifier) or "report" (the report's section 4.4: face /
    non-face by grey-pattern eigenfaces + SVM on background-masked crops,
    :func:`~ntuhr_faces.classifiers.report_face_config`; identity eigenfaces of
    background-masked crops + SVM, :func:`~ntuhr_faces.classifiers.report_identity_config`,
    for both the per-person SVMs and the closed-set identifier). The pose stage, the skin
    model and the training data are the same for both.
    """
    _check_kind(kind)
    faces_root = Path(faces_root)
    say = log or (lambda msg: None)
    if not faces_root.is_dir():
        raise NoTrainingData(f"face data folder {faces_root} does not exist")
    trained_on: dict = {"root": str(faces_root)}
    t0 = time.perf_counter()
    photos = datasets.load_caltech_faces(faces_root / "caltech101")[:caltech_train]
    fitted = SkinModel.fit(skin_samples([p for _, p in photos]))
    # one camera's white balance does not transfer: pool the fit (30 %) with the generic
    # prior (moment matching); the pipeline then adapts it to the robot's own camera
    skin = SkinModel().merged(fitted, SKIN_FIT_WEIGHT)
    trained_on["skin"] = (
        f"caltech101/Faces_easy first {len(photos)} images ({fitted.n_samples} px), pooled "
        f"with the generic prior at weight {SKIN_FIT_WEIGHT}"
    )
    say(f"skin model fitted on {fitted.n_samples} pixels")
    cmu = datasets.load_cmu_pose(faces_root / "cmu_pose")
    users = sorted({u for u, _, _ in cmu})
    pose_users = users if pose_subjects is None else users[:pose_subjects]
    cmu_train = [(u, p, g) for u, p, g in cmu if u in pose_users]
    nonfaces = datasets.load_caltech_nonfaces(faces_root / "caltech101")
    neg_imgs = [img for items in nonfaces.values() for _, img in items[: len(items) // 2]]
    training = training or DetectorTraining(crops_per_negative=nonface_per_image)
    face_pos = face_photo_crops([p for _, p in photos], rng, training) + [g for _, _, g in cmu_train]
    face_config = report_face_config() if kind == "report" else None
    face = train_face_detector(face_pos, neg_imgs, face_backgrounds([p for _, p in photos]), rng,
                               training, face_config)
    trained_on["kind"] = kind
    trained_on["face"] = {
        "stage": face.config.to_dict(),
        "positives": f"{len(photos)} Caltech face crops + {len(cmu_train)} CMU images, mirrored and "
        f"scale-jittered ({face.n_train['faces']} crops)",
        "negatives": f"{face.n_train['nonfaces']} random and mined crops of {len(neg_imgs)} Caltech non-face "
        "photos (first half per class) and face-photo backgrounds",
        "training": training.to_dict(),
    }
    say(f"face/non-face trained on {face.n_train['faces']} faces, {face.n_train['nonfaces']} non-faces")
    pose_crops, pose_labels = pose_training_set(cmu_train, pose_framing)
    pose = PoseClassifier(CMU_VIEWS, mirror=CMU_MIRROR).fit(pose_crops, pose_labels, rng)
    trained_on["pose"] = {"views": list(CMU_VIEWS), "cmu_subjects": pose_users}
    say(f"pose trained on {len(cmu_train)} CMU images of {len(pose_users)} subjects")
    bank = identity_bank(kind)
    trained_on["identity"] = {"stage": bank.config.to_dict(),
                              "identifier_stage": bank.identifier_config.stage.to_dict()}
    strangers: dict[str, list[np.ndarray]] = {}
    for _, p, g in cmu_train:
        strangers.setdefault(p, []).append(g)
    bank.set_strangers(strangers, rng)
    trained_on["identity_strangers"] = f"CMU subjects {pose_users}"
    trained_on["train_seconds"] = round(time.perf_counter() - t0, 1)
    return FaceModel(skin, face, pose, bank, {"created": _now(), "trained_on": trained_on})


def cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "ntuhr" / "faces"


def private_cache_dir() -> Path:
    """:func:`cache_dir`, created 0700 if needed; ModelFormatError if it belongs to another
    user (its files could be anybody's), made 0700 if others may write to it."""
    d = cache_dir()
    d.mkdir(mode=0o700, parents=True, exist_ok=True)
    st = d.lstat()
    if not stat.S_ISDIR(st.st_mode):
        raise ModelFormatError(f"the face model cache {d} is not a folder: remove it or set XDG_CACHE_HOME")
    if st.st_uid != os.getuid():
        raise ModelFormatError(
            f"the face model cache {d} belongs to uid {st.st_uid}, not to you (uid {os.getuid()}): "
            "remove it or set XDG_CACHE_HOME"
        )
    if st.st_mode & 0o077:
        os.chmod(d, 0o700)
    return d


def check_own_file(path: Path) -> None:
    """ModelFormatError unless ``path`` is a regular file of this user that others cannot write."""
    st = path.lstat()
    if not stat.S_ISREG(st.st_mode):
        raise ModelFormatError(f"{path} is not a regular file")
    if st.st_uid != os.getuid():
        raise ModelFormatError(f"{path} belongs to uid {st.st_uid}, not to you: not loading it")
    if st.st_mode & 0o022:
        raise ModelFormatError(f"{path} may be written by others (mode {stat.S_IMODE(st.st_mode):o}): not loading it")


def _check_kind(kind: str) -> None:
    if kind not in KINDS:
        raise ValueError(f"model kind {kind!r} must be one of {KINDS}")


def default_model_path(kind: str = "default") -> Path:
    """The model file of ``kind``: ``$NTUHR_FACES_MODEL`` for the default kind if set, else
    ``<cache>/<kind>-v<FORMAT_VERSION>.model``."""
    _check_kind(kind)
    env = os.environ.get("NTUHR_FACES_MODEL")
    if env and kind == "default":
        return Path(env).expanduser()
    return cache_dir() / f"{kind}-v{FORMAT_VERSION}.model"


def default_model(rng: np.random.Generator | None = None, log=None, kind: str = "default") -> FaceModel:
    """Load the cached model of ``kind`` (see :func:`train_from_data`), training and caching
    it from the shared data if needed.

    A cached model of another format version is rebuilt; a file named by
    ``$NTUHR_FACES_MODEL`` (the default kind only) is never overwritten.

    Raises
    ------
    NoTrainingData
        when no model file exists and ``$NTUHR_DATA/faces`` is missing.
    ModelFormatError
        when ``$NTUHR_FACES_MODEL`` names a missing or incompatible file.
    """
    path = default_model_path(kind)
    from_env = bool(os.environ.get("NTUHR_FACES_MODEL")) and kind == "default"
    if not from_env:
        private_cache_dir()
    if path.is_file() or path.is_symlink():
        try:
            if not from_env:
                check_own_file(path)
            return FaceModel.load(path)
        except ModelFormatError as exc:
            if from_env:
                raise  # the user's own file: say so, never overwrite it
            (log or (lambda m: None))(f"cached model is unusable ({exc}); rebuilding it")
    elif from_env:
        raise ModelFormatError(f"NTUHR_FACES_MODEL names {path}, which does not exist")
    from ntuhr_bringup.datapath import data_dir

    root = data_dir() / "faces"
    if not root.is_dir():
        raise NoTrainingData(
            f"no face model at {path} and no face data at {root}: set NTUHR_DATA to the shared "
            "data folder (or NTUHR_FACES_MODEL to a model file made with `ntuhr faces train`); "
            "running tracking-only"
        )
    model = train_from_data(root, rng or np.random.default_rng(0), log=log, kind=kind)
    model.save(path)
    return model
