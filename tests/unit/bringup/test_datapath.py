"""The shared data are found from a checkout and from a non-editable install, else the error
names NTUHR_DATA."""

from __future__ import annotations

import pytest

from ntuhr_bringup import datapath

pytestmark = pytest.mark.unit


def _checkout(root):
    root.mkdir(parents=True)
    (root / "pyproject.toml").write_text('[project]\nname = "ntuhr"\n')
    (root / "ntuhr_bringup").mkdir()
    return root


@pytest.fixture
def installed(tmp_path, monkeypatch):
    """This code as a non-editable install: it lives in site-packages, beside no checkout."""
    site = tmp_path / "venv" / "lib" / "site-packages"
    site.mkdir(parents=True)
    monkeypatch.setattr(datapath, "REPO_ROOT", site)
    monkeypatch.delenv("NTUHR_DATA", raising=False)
    return site


def test_the_variable_comes_first(tmp_path, monkeypatch):
    monkeypatch.setenv("NTUHR_DATA", str(tmp_path / "mine"))
    assert datapath.data_dir() == tmp_path / "mine"
    with pytest.raises(FileNotFoundError, match="NTUHR_DATA=.* does not exist"):
        datapath.require_data("faces")


def test_an_editable_checkout_finds_the_data_beside_it(tmp_path, monkeypatch):
    repo = _checkout(tmp_path / "work" / "ntuhr")
    (tmp_path / "work" / "shared" / "data").mkdir(parents=True)
    monkeypatch.setattr(datapath, "REPO_ROOT", repo)
    monkeypatch.delenv("NTUHR_DATA", raising=False)
    monkeypatch.chdir(tmp_path)
    assert datapath.data_dir() == (tmp_path / "work" / "shared" / "data").resolve()


def test_an_installed_copy_run_inside_a_checkout_finds_the_data_beside_it(tmp_path, monkeypatch, installed):
    repo = _checkout(tmp_path / "work" / "ntuhr")
    (tmp_path / "work" / "shared" / "data" / "faces").mkdir(parents=True)
    monkeypatch.chdir(repo / "ntuhr_bringup")
    assert datapath.data_dir() == (tmp_path / "work" / "shared" / "data").resolve()
    assert datapath.require_data("faces").is_dir()


def test_an_installed_copy_with_no_data_names_the_variable(tmp_path, monkeypatch, installed):
    monkeypatch.chdir(tmp_path)
    assert not datapath.data_dir().is_dir()
    with pytest.raises(FileNotFoundError, match="NTUHR_DATA is not set and no shared data were found.*set NTUHR_DATA"):
        datapath.require_data("faces")
    # nothing beside site-packages is taken for the data
    assert "site-packages" not in datapath.missing_data_reason()
