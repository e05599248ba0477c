"""``ntuhr faces ...`` end to end on generated data sets written to tmp_path."""

import json

import cv2
import numpy as np
import pytest

from ntuhr_bringup.cli import main
from ntuhr_faces.synthetic import VIEWS, synthetic_face

pytestmark = pytest.mark.unit


@pytest.fixture(scope="module")
def model_file(small_model, tmp_path_factory):
    return str(small_model.save(tmp_path_factory.mktemp("m") / "small.model"))


def run(capsys, *argv):
    code = main(["faces", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_eval_enrols_first_half_and_tests_the_rest(tmp_path, model_file, capsys):
    rng = np.random.default_rng(0)
    for k in range(5):
        d = tmp_path / "ids" / f"person{k}"
        d.mkdir(parents=True)
        for i in range(1, 9):  # 1..8: natural order puts 2 before 10
            cv2.imwrite(str(d / f"{i}.png"), synthetic_face(k, rng))
    code, out, _ = run(capsys, "eval", "--identities", str(tmp_path / "ids"), "--model", model_file, "--json")
    assert code == 0
    r = json.loads(out)
    assert r["n_test"] == 20 and r["n_identities"] == 5
    assert r["closed_set_accuracy"] >= 0.8
    assert 0.0 <= r["accuracy"] <= r["closed_set_accuracy"]
    assert r["ms_per_face"] > 0


def test_eval_pose_reports_accuracy(tmp_path, model_file, capsys):
    rng = np.random.default_rng(1)
    for user in ("u1", "u2"):
        d = tmp_path / "pose" / user
        d.mkdir(parents=True)
        for v in VIEWS:
            for e in ("neutral", "happy"):
                cv2.imwrite(str(d / f"{user}_{v}_{e}_open_2.pgm"), synthetic_face(20 + len(user), rng, view=v))
    code, out, _ = run(capsys, "eval-pose", "--data", str(tmp_path / "pose"), "--model", model_file, "--json")
    assert code == 0
    r = json.loads(out)
    assert r["n_test"] == 16 and r["accuracy"] >= 0.75


def test_track_reports_success_and_fps(tmp_path, model_file, capsys):
    d = tmp_path / "seq" / "img"
    d.mkdir(parents=True)
    truth = []
    for k in range(20):
        img = np.full((96, 128, 3), (120, 110, 100), np.uint8)
        cx, cy = 40 + 2 * k, 48
        cv2.ellipse(img, (cx, cy), (12, 15), 0, 0, 360, (30, 30, 40), -1)
        cv2.ellipse(img, (cx, cy + 2), (9, 11), 0, 0, 360, (122, 138, 184), -1)
        cv2.imwrite(str(d / f"{k + 1:04d}.png"), img)
        truth.append(f"{cx - 12}\t{cy - 15}\t24\t30")
    (tmp_path / "seq" / "gt.txt").write_text("\n".join(truth) + "\n")
    args = ["track", "--frames", str(d), "--truth", str(tmp_path / "seq" / "gt.txt"), "--model", model_file, "--json"]
    code, out, _ = run(capsys, *args)
    assert code == 0
    r = json.loads(out)
    assert r["n_frames"] == 20 and r["success_rate"] >= 0.9 and r["fps"] > 0
    code, out, _ = run(capsys, *args, "--method", "camshift")
    assert code == 0 and json.loads(out)["method"] == "camshift"


def test_enrol_and_info(tmp_path, model_file, capsys):
    rng = np.random.default_rng(2)
    crops = tmp_path / "carol"
    crops.mkdir()
    for i in range(4):
        cv2.imwrite(str(crops / f"{i}.png"), synthetic_face(9, rng))
    out_model = tmp_path / "with_carol.model"
    code, out, _ = run(capsys, "enrol", "--name", "carol", "--crops", str(crops), "--model", model_file,
                       "--out", str(out_model), "--json")
    assert code == 0 and json.loads(out)["identities"] == ["carol"]
    code, out, _ = run(capsys, "info", "--model", str(out_model), "--json")
    assert code == 0 and json.loads(out)["identities"] == ["carol"]


def test_bad_inputs_exit_2_with_a_reason(tmp_path, model_file, capsys):
    code, _, err = run(capsys, "eval", "--identities", str(tmp_path / "none"), "--model", model_file)
    assert code == 2 and "does not exist" in err
    (tmp_path / "bad.model").write_bytes(b"nope\n")
    code, _, err = run(capsys, "eval", "--identities", str(tmp_path), "--model", str(tmp_path / "bad.model"))
    assert code == 2 and "not an ntuhr faces model" in err
    code, _, err = run(capsys, "track", "--frames", str(tmp_path / "none"), "--truth", str(tmp_path / "t.txt"))
    assert code == 2 and "does not exist" in err
    code, _, err = run(capsys, "train", "--data", str(tmp_path / "none"))
    assert code == 2 and "does not exist" in err


def test_train_builds_the_kind_asked_for(tmp_path, small_model, capsys, monkeypatch):
    from ntuhr_faces import face_model

    kinds = []
    monkeypatch.setattr(face_model, "train_from_data", lambda *a, **k: (kinds.append(k["kind"]), small_model)[1])
    (tmp_path / "faces").mkdir()
    out = tmp_path / "r.model"
    code, _, _ = run(capsys, "train", "--kind", "report", "--data", str(tmp_path / "faces"), "--out", str(out))
    assert code == 0 and kinds == ["report"] and out.is_file()
    with pytest.raises(SystemExit) as exc:
        run(capsys, "train", "--kind", "paper")
    assert exc.value.code == 2 and "invalid choice: 'paper'" in capsys.readouterr().err
