"""Gallery enrolment: entries parsed into people, faces cut out of photos as the pipeline cuts
them out of frames, everyone enrolled at once, a cache key that follows the photos.

Everything here is generated (synthetic faces pasted into colour photos); no shared data."""

from __future__ import annotations

import os

import cv2
import numpy as np
import pytest

from ntuhr_faces.errors import GalleryError, TrainingError
from ntuhr_faces.face_model import FaceModel
from ntuhr_faces.gallery import (
    Gallery,
    GalleryPerson,
    cached_model_path,
    enrol_gallery,
    expand_ranges,
    parse_gallery,
)
from ntuhr_faces.pipeline import FacePipeline, PipelineConfig, photo_face_crop
from ntuhr_faces.synthetic import paste_face, render_blobs, synthetic_face

pytestmark = pytest.mark.unit

PEOPLE = {"alice": 3, "bob": 11}  # name -> synthetic identity


def _photo(identity: int, rng: np.random.Generator, size=(46, 56)) -> tuple[np.ndarray, tuple[int, int, int, int]]:
    """A colour "photo": one synthetic face at a random place on a grey, noisy background."""
    img = render_blobs((120, 160), [], rng)  # background only
    w, h = size
    x, y = int(rng.integers(10, 160 - w - 10)), int(rng.integers(8, 120 - h - 8))
    paste_face(img, synthetic_face(identity, rng, size=size), x, y)
    return img, (x, y, w, h)


def _write_photos(folder, identity: int, n: int, rng, start: int = 1) -> list:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for k in range(start, start + n):
        img, _ = _photo(identity, rng)
        p = folder / f"img_{k:04d}.png"
        cv2.imwrite(str(p), img)
        paths.append(p)
    return paths


@pytest.fixture
def model(small_model, tmp_path) -> FaceModel:
    """A fresh copy of the synthetic model (enrolment changes it)."""
    return FaceModel.load(small_model.save(tmp_path / "base.model"))


def test_numbered_ranges_expand_zero_padded_as_written():
    assert expand_ranges("a{08..11}.jpg") == ["a08.jpg", "a09.jpg", "a10.jpg", "a11.jpg"]
    assert expand_ranges("{9..10}") == ["9", "10"]
    assert expand_ranges("x{1..2}y{1..2}") == ["x1y1", "x1y2", "x2y1", "x2y2"]
    assert expand_ranges("no range") == ["no range"]
    with pytest.raises(GalleryError, match="runs backwards"):
        expand_ranges("a{5..2}")


def test_entries_name_people_by_folder_file_pattern_and_range(tmp_path):
    rng = np.random.default_rng(0)
    root = tmp_path / "people"
    _write_photos(root / "alice", 3, 3, rng)
    _write_photos(root / "bob", 11, 2, rng)
    (root / "notes.txt").write_text("not a person")
    flat = tmp_path / "flat"
    shots = _write_photos(flat, 5, 6, rng)
    g = parse_gallery([str(root), ""])
    assert g.names == ["alice", "bob"] and g.absent == ()
    assert [len(p.photos) for p in g.people] == [3, 2]
    # several entries of one name merge; a photo named twice counts once
    g = parse_gallery([f"carol={flat}/img_{{0001..0003}}.png", f"carol={flat}/img_000[3-4].png",
                       f"carol={shots[5]}", f"dave={flat}"])
    carol = dict((p.name, p.photos) for p in g.people)["carol"]
    assert [p.name for p in carol] == ["img_0001.png", "img_0002.png", "img_0003.png", "img_0004.png", "img_0006.png"]
    assert len(dict((p.name, p.photos) for p in g.people)["dave"]) == 6


def test_absent_shared_data_are_skipped_and_other_missing_paths_are_errors(tmp_path, monkeypatch):
    monkeypatch.setenv("NTUHR_DATA", str(tmp_path / "no_data_here"))
    g = parse_gallery(["eve=data://faces/eve/*.jpg", "data://faces/people"])
    assert g.people == () and g.absent == ("eve=data://faces/eve/*.jpg", "data://faces/people")
    with pytest.raises(GalleryError, match="names no image"):
        parse_gallery([f"eve={tmp_path}/missing_*.jpg"])
    with pytest.raises(GalleryError, match="does not exist"):
        parse_gallery([str(tmp_path / "missing_folder")])
    (tmp_path / "empty").mkdir()
    with pytest.raises(GalleryError, match="holds no <name>/<photos> folders"):
        parse_gallery([str(tmp_path / "empty")])
    _write_photos(tmp_path / "x", 3, 1, np.random.default_rng(1))
    for bad in ("unknown", "a;b", ""):
        with pytest.raises(GalleryError, match="not allowed"):
            parse_gallery([f"{bad}={tmp_path / 'x'}"])


def test_the_photo_crop_is_the_face_framed_as_in_the_pipeline(model):
    rng = np.random.default_rng(2)
    for _ in range(5):
        img, (x, y, w, h) = _photo(3, rng)
        got = photo_face_crop(model, img)
        assert got is not None
        crop, score = got
        assert score > PipelineConfig().face_threshold
        # the face-mask box (or the window) plus the crop margin: about the face's size
        assert 0.6 * w <= crop.shape[1] <= 1.6 * w and 0.5 * h <= crop.shape[0] <= 1.6 * h
    assert photo_face_crop(model, render_blobs((120, 160), [], rng)) is None  # no skin: no face


def test_a_gallery_is_enrolled_and_recognised_in_frames(model, tmp_path):
    rng = np.random.default_rng(3)
    for name, identity in PEOPLE.items():
        _write_photos(tmp_path / "people" / name, identity, 6, rng)
    cv2.imwrite(str(tmp_path / "people" / "bob" / "img_0099.png"), render_blobs((120, 160), [], rng))  # no face
    grey = synthetic_face(PEOPLE["alice"], rng)  # a grey face crop is taken as it is
    cv2.imwrite(str(tmp_path / "people" / "alice" / "crop.pgm"), grey)
    report = enrol_gallery(model, parse_gallery([str(tmp_path / "people")]), np.random.default_rng(0))
    assert sorted(model.identities.names) == ["alice", "bob"]
    assert "crop.pgm" in report.used["alice"] and len(report.used["alice"]) >= 5
    assert report.rejected["bob"] == ["img_0099.png"]
    assert "bob (" in report.summary() and model.provenance["gallery"]["used"] == report.used
    # frames the gallery never saw: each person named (voted over frames, as the node does)
    for name, identity in PEOPLE.items():
        pipe = FacePipeline(model, PipelineConfig(classify_every=1))
        for _ in range(6):
            frame = render_blobs((160, 240), [], rng)
            paste_face(frame, synthetic_face(identity, rng), 90, 50)
            faces = pipe.process(frame)
        assert [f.identity for f in faces] == [name]


def test_a_gallery_replaces_people_of_its_names(model, tmp_path):
    rng = np.random.default_rng(4)
    bobs = [synthetic_face(PEOPLE["bob"], rng) for _ in range(12)]
    model.enrol("alice", bobs[:6], rng)  # bob's face enrolled as alice
    assert "alice" in {r.identity for r in model.classify(bobs[6:])}
    _write_photos(tmp_path / "p" / "alice", PEOPLE["alice"], 6, rng)
    _write_photos(tmp_path / "p" / "bob", PEOPLE["bob"], 6, rng)
    report = enrol_gallery(model, parse_gallery([str(tmp_path / "p")]), np.random.default_rng(0))
    assert sorted(model.identities.names) == ["alice", "bob"]
    # only the gallery's crops are alice's now (each crop enrolled as 10 augmented ones)
    pooled = model.identities._rec[model.identities.POOLED]
    assert pooled.gallery["alice"].shape[0] == 10 * len(report.used["alice"])
    assert "alice" not in {r.identity for r in model.classify(bobs[6:])}
    alices = [synthetic_face(PEOPLE["alice"], rng) for _ in range(8)]
    assert {r.identity for r in model.classify(alices)} - {"unknown"} == {"alice"}


def test_enrolment_stops_when_asked(model, tmp_path):
    _write_photos(tmp_path / "p" / "alice", 3, 2, np.random.default_rng(5))
    with pytest.raises(TrainingError, match="stopped"):
        enrol_gallery(model, parse_gallery([str(tmp_path / "p")]), np.random.default_rng(0), should_stop=lambda: True)
    assert model.identities.names == []


def test_the_cache_key_follows_the_base_model_and_the_photos(model, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    photos = _write_photos(tmp_path / "p" / "alice", 3, 2, np.random.default_rng(6))
    base = model.save(tmp_path / "m.model")
    g = parse_gallery([str(tmp_path / "p")])
    key = cached_model_path(base, g)
    assert key.parent == tmp_path / "cache" / "ntuhr" / "faces" and key.name.startswith("gallery-")
    assert cached_model_path(base, parse_gallery([str(tmp_path / "p")])) == key
    st = photos[0].stat()
    os.utime(photos[0], ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # a photo changed
    assert cached_model_path(base, g) != key
    key2 = cached_model_path(base, g)
    model.save(base)  # the base model rewritten (e.g. after a live enrolment)
    os.utime(base, ns=(base.stat().st_atime_ns, base.stat().st_mtime_ns + 10**9))
    assert cached_model_path(base, g) != key2
    other = Gallery((GalleryPerson("bob", tuple(photos)),))
    assert cached_model_path(base, other) != cached_model_path(base, g)
