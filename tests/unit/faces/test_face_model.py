import json

import numpy as np
import pytest

from ntuhr_faces import face_model as model_mod
from ntuhr_faces.errors import ModelFormatError, NoTrainingData
from ntuhr_faces.face_model import MAGIC, FaceModel, read_header
from ntuhr_faces.synthetic import VIEWS, synthetic_face

pytestmark = pytest.mark.unit


def test_save_load_round_trip_keeps_answers_and_provenance(small_model, tmp_path):
    rng = np.random.default_rng(0)
    m = FaceModel.load(small_model.save(tmp_path / "a.model"))
    m.enrol("alice", [synthetic_face(1, rng, view=v) for v in VIEWS], rng)
    path = m.save(tmp_path / "b.model")
    header = read_header(path)
    assert header["format_version"] == model_mod.FORMAT_VERSION
    assert header["identities"] == ["alice"]
    assert header["trained_on"] == {"synthetic": 60, "kind": "default"}
    assert set(header["versions"]) >= {"sklearn", "numpy", "opencv"}
    m2 = FaceModel.load(path)
    crops = [synthetic_face(1, rng, view=v) for v in VIEWS]
    assert [r.identity for r in m2.classify(crops)] == [r.identity for r in m.classify(crops)]
    assert m2.provenance["enrolled"][0]["name"] == "alice"


def test_a_model_saved_before_the_illumination_option_loads_and_scores_alike(small_model, tmp_path):
    """Format 3 files written before ``StageConfig.illumination`` existed hold stage configs
    without it: they load as "none" (the patch pipeline they were trained with)."""
    import copy

    rng = np.random.default_rng(0)
    old = copy.deepcopy(small_model)
    object.__delattr__(old.face.config, "illumination")  # as an older file has it
    assert "illumination" not in vars(old.face.config)
    m = FaceModel.load(old.save(tmp_path / "old.model"))
    assert m.face.config.illumination == "none"
    crops = [synthetic_face(k, rng) for k in range(4)]
    assert np.allclose(m.face.score(crops), small_model.face.score(crops))


def test_incompatible_version_is_rejected_with_a_clear_message(small_model, tmp_path):
    path = small_model.save(tmp_path / "m.model")
    raw = path.read_bytes().split(b"\n", 2)
    header = json.loads(raw[1])
    header["format_version"] = 99
    path.write_bytes(b"\n".join([raw[0], json.dumps(header).encode(), raw[2]]))
    with pytest.raises(ModelFormatError, match=rf"format version 99, this ntuhr reads version {model_mod.FORMAT_VERSION}"):
        FaceModel.load(path)


def test_bad_files(tmp_path):
    with pytest.raises(ModelFormatError, match="does not exist"):
        FaceModel.load(tmp_path / "missing.model")
    (tmp_path / "x.model").write_bytes(b"hello\n{}\n")
    with pytest.raises(ModelFormatError, match="bad magic"):
        FaceModel.load(tmp_path / "x.model")
    (tmp_path / "y.model").write_bytes(MAGIC + b"{not json\n")
    with pytest.raises(ModelFormatError, match="not valid JSON"):
        FaceModel.load(tmp_path / "y.model")
    (tmp_path / "z.model").write_bytes(MAGIC + json.dumps({"format_version": model_mod.FORMAT_VERSION}).encode() + b"\n" + b"garbage")
    with pytest.raises(ModelFormatError, match="cannot be read"):
        FaceModel.load(tmp_path / "z.model")


def test_default_model_without_data_says_what_to_set(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.delenv("NTUHR_FACES_MODEL", raising=False)
    monkeypatch.setenv("NTUHR_DATA", str(tmp_path / "nowhere"))
    with pytest.raises(NoTrainingData, match="set NTUHR_DATA"):
        model_mod.default_model()


def test_default_model_loads_the_cached_file(small_model, tmp_path, monkeypatch):
    monkeypatch.setenv("NTUHR_FACES_MODEL", str(tmp_path / "m.model"))
    small_model.save(tmp_path / "m.model")
    assert model_mod.default_model().views == tuple(VIEWS)


def test_incompatible_cached_default_is_rebuilt_but_a_user_file_is_not(small_model, tmp_path, monkeypatch):
    monkeypatch.setenv("NTUHR_FACES_MODEL", str(tmp_path / "user.model"))
    (tmp_path / "user.model").write_bytes(b"not a model\n")
    with pytest.raises(ModelFormatError, match="bad magic"):
        model_mod.default_model()
    monkeypatch.setenv("NTUHR_FACES_MODEL", str(tmp_path / "missing.model"))
    with pytest.raises(ModelFormatError, match="does not exist"):
        model_mod.default_model()
    # the cache is ours: an unusable cached file is rebuilt (here: no data, so that is said)
    monkeypatch.delenv("NTUHR_FACES_MODEL")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setenv("NTUHR_DATA", str(tmp_path / "nowhere"))
    cached = model_mod.default_model_path()
    cached.parent.mkdir(parents=True)
    cached.write_bytes(b"stale\n")
    with pytest.raises(NoTrainingData, match="set NTUHR_DATA"):
        model_mod.default_model()


def test_the_report_kind_is_cached_beside_the_default_and_trained_as_its_kind(small_model, tmp_path, monkeypatch):
    """``default_model(kind="report")`` (the node's ``model_path: report``) has its own file in
    the private cache, is trained as the report kind when missing, loaded when present, and
    ``$NTUHR_FACES_MODEL`` (a default-kind file of the user's) does not replace it."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.setenv("NTUHR_FACES_MODEL", str(tmp_path / "user.model"))
    monkeypatch.setenv("NTUHR_DATA", str(tmp_path))
    (tmp_path / "faces").mkdir()
    path = model_mod.default_model_path("report")
    assert path == tmp_path / "cache" / "ntuhr" / "faces" / f"report-v{model_mod.FORMAT_VERSION}.model"
    assert model_mod.default_model_path() == tmp_path / "user.model"
    kinds = []
    monkeypatch.setattr(model_mod, "train_from_data", lambda *a, **k: (kinds.append(k["kind"]), small_model)[1])
    model_mod.default_model(kind="report")
    assert kinds == ["report"] and path.is_file()
    assert (path.parent.stat().st_mode & 0o777) == 0o700
    model_mod.default_model(kind="report")  # cached now: loaded, not retrained
    assert kinds == ["report"]
    with pytest.raises(ValueError, match="model kind 'paper'"):
        model_mod.default_model_path("paper")


def test_the_report_kind_has_the_reports_stages():
    from ntuhr_faces.classifiers import report_face_config, report_identity_config
    from ntuhr_faces.synthetic import synthetic_model

    m = synthetic_model(np.random.default_rng(1), n_train=30, kind="report")
    assert m.face.config == report_face_config() and m.identities.config == report_identity_config()
    assert m.identities.identifier_config.stage == report_identity_config()
    default = model_mod.identity_bank("default")
    assert default.config != report_identity_config() and default.identifier_config is not None
