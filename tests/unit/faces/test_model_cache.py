"""No code runs from a model file: a planted or forged file is refused with a reason and the
cached default is retrained; the cache folder is private to its user."""

from __future__ import annotations

import json
import os
import pickle
import stat

import pytest

from ntuhr_faces import face_model as model_mod
from ntuhr_faces.errors import ModelFormatError
from ntuhr_faces.face_model import MAGIC, FaceModel

pytestmark = pytest.mark.unit


class _Boom:
    """What a pickle-era attack looked like: unpickling it runs a command."""

    def __reduce__(self):
        return (os.system, ("touch /tmp/ntuhr-pwned-by-pickle",))


def _header() -> bytes:
    return MAGIC + json.dumps({"format_version": model_mod.FORMAT_VERSION}).encode() + b"\n"


def test_a_file_naming_a_function_is_refused_before_anything_is_built(tmp_path, small_model):
    import skops.io as sio

    path = small_model.save(tmp_path / "m.model")
    good = path.read_bytes().split(b"\n", 2)[2]
    # a well-formed archive whose payload holds a callable (os.system) instead of a classifier
    forged = sio.dumps({"skin": {}, "face": os.system, "pose": None, "identities": None, "provenance": {}})
    path.write_bytes(_header() + forged)
    with pytest.raises(ModelFormatError, match=r"names '(posix|os)\.system', which no face model holds.*planted or forged"):
        FaceModel.load(path)
    assert good  # the genuine file did load (save() above) and holds no such type
    assert FaceModel.load(small_model.save(tmp_path / "again.model")).views == small_model.views


def test_a_pickle_behind_a_valid_header_runs_nothing(tmp_path):
    marker = "/tmp/ntuhr-pwned-by-pickle"
    if os.path.exists(marker):
        os.unlink(marker)
    path = tmp_path / "p.model"
    path.write_bytes(_header() + pickle.dumps(_Boom()))
    with pytest.raises(ModelFormatError, match="cannot be read"):
        FaceModel.load(path)
    assert not os.path.exists(marker)


def test_a_module_outside_the_trusted_ones_is_never_imported(tmp_path, monkeypatch):
    import importlib

    imported = []
    real = importlib.import_module
    monkeypatch.setattr(importlib, "import_module", lambda name, *a: (imported.append(name), real(name, *a))[1])
    assert not model_mod._trusted_type("antigravity.fly")
    assert not model_mod._trusted_type("builtins.eval")
    assert not model_mod._trusted_type("sklearn.utils.validation.check_array")  # a function
    assert model_mod._trusted_type("sklearn.decomposition.PCA")
    assert "antigravity" not in imported and "builtins" not in imported


def test_the_cache_is_created_private_and_a_forged_cached_model_is_retrained(small_model, tmp_path, monkeypatch):
    monkeypatch.delenv("NTUHR_FACES_MODEL", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    data = tmp_path / "data"
    (data / "faces").mkdir(parents=True)
    monkeypatch.setenv("NTUHR_DATA", str(data))
    trained = []
    monkeypatch.setattr(model_mod, "train_from_data", lambda *a, **k: (trained.append(1), small_model)[1])
    cached = model_mod.default_model_path()
    cached.parent.mkdir(parents=True, mode=0o755)
    cached.write_bytes(_header() + pickle.dumps(_Boom()))  # planted
    said = []
    m = model_mod.default_model(log=said.append)
    assert trained == [1] and m is small_model
    assert any("cached model is unusable" in s and "cannot be read" in s for s in said), said
    assert stat.S_IMODE(cached.parent.stat().st_mode) == 0o700  # tightened
    assert stat.S_IMODE(cached.stat().st_mode) == 0o600
    assert FaceModel.load(cached).views == small_model.views  # the retrained model replaced it
    # a cached file others may write to is not loaded either
    os.chmod(cached, 0o666)
    model_mod.default_model(log=said.append)
    assert trained == [1, 1] and "may be written by others" in said[-1]


def test_a_cache_folder_of_another_user_is_refused(tmp_path, monkeypatch):
    monkeypatch.delenv("NTUHR_FACES_MODEL", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    model_mod.cache_dir().mkdir(parents=True)
    me = os.getuid()
    monkeypatch.setattr(model_mod.os, "getuid", lambda: me + 1)
    with pytest.raises(ModelFormatError, match=r"belongs to uid \d+, not to you .*set XDG_CACHE_HOME"):
        model_mod.default_model()
