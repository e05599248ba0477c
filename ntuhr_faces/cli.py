"""``ntuhr faces ...``: train, evaluate, track, enrol, inspect.

Examples::

    ntuhr faces train --out ~/faces.model            # from $NTUHR_DATA/faces
    ntuhr faces eval --identities ../shared/data/faces/orl_att --json
    ntuhr faces eval-pose --data ../shared/data/faces/cmu_pose --json
    ntuhr faces track ../shared/data/faces/tracking/David --json   # OTB layout, one-pass
    ntuhr faces enrol --name alice --crops ~/alice_crops
    ntuhr faces gallery ~/people --out ~/people.model      # ~/people/<name>/<photos>
    ntuhr faces gallery 'bob=~/photos/bob_*.jpg' --json
    ntuhr faces info

Without ``--model`` the default model is used (trained from the shared data on first use and
cached, see :mod:`ntuhr_faces.face_model`).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from ntuhr_bringup import argtypes

METHODS = ("adaptive", "multicamshift", "report", "pipeline", "camshift", "opencv-camshift", "mil")  # ntuhr_faces.sequence


def register(subparsers) -> None:
    p = subparsers.add_parser("faces", help="face tracking and recognition (train, eval, track)")
    sub = p.add_subparsers(dest="faces_command", metavar="ACTION")
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])

    def common(q, model=True):
        if model:
            q.add_argument("--model", type=Path, help="model file (default: the cached default model)")
        q.add_argument("--json", action="store_true", help="print one JSON object")
        q.add_argument("--seed", type=argtypes.seed, default=0, help="random seed")

    t = sub.add_parser("train", help="build a model from the shared face data")
    t.add_argument("--data", type=Path, help="faces data folder (default: $NTUHR_DATA/faces)")
    t.add_argument("--out", type=Path, help="model file to write (default: the cache path of --kind)")
    t.add_argument("--kind", choices=("default", "report"), default="default",
                   help="default (HOG face / non-face, CV-chosen identity SVM) or report (the report's "
                        "grey-pattern eigenfaces + SVM stages, docs/report.md)")
    t.add_argument("--pose-subjects", type=argtypes.non_negative_int, default=8,
                   help="train pose on the first N CMU subjects (0: all), the rest stay unseen")
    common(t, model=False)
    t.set_defaults(func=cmd_train)

    e = sub.add_parser("eval", help="identity accuracy: enrol the first half of each identity, test the rest")
    e.add_argument("--identities", type=Path, required=True, help="DIR/<identity>/<image>")
    e.add_argument("--margin", type=argtypes.non_negative_float, help="unknown margin (default: the model's)")
    common(e)
    e.set_defaults(func=cmd_eval)

    ep = sub.add_parser("eval-pose", help="pose-view accuracy on a cmu_pose-like folder")
    ep.add_argument("--data", type=Path, required=True, help="DIR/<user>/<user>_<pose>_..._2.pgm")
    common(ep)
    ep.set_defaults(func=cmd_eval_pose)

    tr = sub.add_parser("track", help="track one face through an OTB-layout sequence from its first truth box")
    tr.add_argument("sequence", type=Path, nargs="?",
                    help="OTB folder: img/*.jpg and groundtruth_rect.txt (line k: x,y,w,h of the k-th image)")
    tr.add_argument("--frames", type=Path, help="instead of SEQUENCE: a folder of frames (sorted order)")
    tr.add_argument("--truth", type=Path, help="with --frames: line k is x y w h of frame k")
    tr.add_argument("--method", choices=METHODS, default="adaptive",
                    help="adaptive (default), multicamshift (skin + head), camshift (CbCr skin), "
                         "opencv-camshift (hue of the first box), mil (cv2.TrackerMIL)")
    common(tr)
    tr.set_defaults(func=cmd_track)

    en = sub.add_parser("enrol", help="enrol a person from a folder of face crops into a model")
    en.add_argument("--name", required=True)
    en.add_argument("--crops", type=Path, required=True, help="folder of face crops of that person")
    en.add_argument("--out", type=Path, help="where to write the model (default: overwrite --model)")
    common(en)
    en.set_defaults(func=cmd_enrol)

    g = sub.add_parser("gallery", help="enrol people from photos into a model (the node's gallery parameter)")
    g.add_argument("entries", nargs="+", metavar="ENTRY",
                   help="DIR (DIR/<name>/<photos>) or name=PATH (a folder, a file or a pattern with * ? [] "
                        "and {0001..0020}); data://... lies inside $NTUHR_DATA")
    g.add_argument("--out", type=Path, help="where to write the model (default: overwrite --model)")
    common(g)
    g.set_defaults(func=cmd_gallery)

    i = sub.add_parser("info", help="print a model file's header (format, provenance, people)")
    common(i)
    i.set_defaults(func=cmd_info)


def _fail(msg: str):
    from ntuhr_bringup.cli import CliError

    raise CliError(msg)


def _log(msg: str) -> None:
    print(f"ntuhr faces: {msg}", file=sys.stderr)


def _load_model(args):
    import numpy as np

    from ntuhr_faces.errors import ModelFormatError, NoTrainingData
    from ntuhr_faces.face_model import FaceModel, default_model, default_model_path

    try:
        if args.model is not None:
            return FaceModel.load(args.model)
        if not default_model_path().is_file():
            _log(f"no model at {default_model_path()}: training the default model from the shared data")
        return default_model(np.random.default_rng(args.seed), log=_log)
    except (ModelFormatError, NoTrainingData) as exc:
        _fail(str(exc))


def _emit(args, result: dict, lines: list[str]) -> int:
    if args.json:
        print(json.dumps(result, sort_keys=True))
    else:
        print("\n".join(lines))
    return 0


def cmd_train(args) -> int:
    import numpy as np

    from ntuhr_bringup.datapath import data_dir
    from ntuhr_faces.errors import FacesError
    from ntuhr_faces.face_model import default_model_path, train_from_data

    root = args.data or data_dir() / "faces"
    if not root.is_dir():
        _fail(f"face data folder {root} does not exist (set NTUHR_DATA or pass --data)")
    if args.pose_subjects < 0:
        _fail(f"--pose-subjects {args.pose_subjects} must be >= 0")
    out = args.out or default_model_path(args.kind)
    t0 = time.perf_counter()
    try:
        model = train_from_data(
            root, np.random.default_rng(args.seed), pose_subjects=args.pose_subjects or None, log=_log,
            kind=args.kind,
        )
    except FacesError as exc:
        _fail(str(exc))
    model.save(out)
    result = {"model": str(out), "seconds": round(time.perf_counter() - t0, 1),
              "trained_on": model.provenance["trained_on"]}
    return _emit(args, result, [f"wrote {out} in {result['seconds']} s"])


def cmd_eval(args) -> int:
    import numpy as np

    from ntuhr_faces import datasets
    from ntuhr_faces.classifiers import UNKNOWN
    from ntuhr_faces.errors import FacesError

    model = _load_model(args)
    if model.identities is None or model.pose is None:
        _fail("the model has no identity/pose stage")
    if args.margin is not None:
        if args.margin < 0:
            _fail(f"--margin {args.margin} must be >= 0")
        model.identities.margin = float(args.margin)
    try:
        people = datasets.load_identities(args.identities)
    except FacesError as exc:
        _fail(str(exc))
    rng = np.random.default_rng(args.seed)
    gallery, test = {}, []
    for name, items in people.items():
        k = len(items) // 2
        if k < 1 or len(items) - k < 1:
            continue
        crops = [g for _, g in items[:k]]
        gallery[name] = (crops, model.pose.predict(crops))
        test += [(name, g) for _, g in items[k:]]
    if len(gallery) < 2 or not test:
        _fail(f"{args.identities} needs >= 2 identities with >= 2 images each")
    t0 = time.perf_counter()
    model.identities.enrol_many(gallery, rng)
    enrol_s = time.perf_counter() - t0
    crops = [g for _, g in test]
    t0 = time.perf_counter()
    face_scores = model.face.score(crops) if model.face is not None else np.full(len(crops), np.inf)
    views = model.pose.predict(crops)
    recs = model.identities.recognise(crops, views)
    dt = time.perf_counter() - t0
    truth = [n for n, _ in test]
    correct = [r.identity == n for r, n in zip(recs, truth, strict=True)]
    result = {
        "accuracy": float(np.mean(correct)),
        "closed_set_accuracy": float(np.mean([r.best == n for r, n in zip(recs, truth, strict=True)])),
        "unknown_rate": float(np.mean([r.identity == UNKNOWN for r in recs])),
        "face_accept_rate": float(np.mean(face_scores > (model.face.threshold if model.face else 0))),
        "n_test": len(test),
        "n_identities": len(gallery),
        "ms_per_face": 1000.0 * dt / len(test),
        "enrol_seconds": round(enrol_s, 2),
        "margin": model.identities.margin,
        "views": {v: views.count(v) for v in sorted(set(views))},
    }
    return _emit(args, result, [
        f"accuracy {result['accuracy']:.3f} (closed-set {result['closed_set_accuracy']:.3f}, "
        f"unknown {result['unknown_rate']:.3f}) on {len(test)} faces of {len(gallery)} people, "
        f"{result['ms_per_face']:.2f} ms/face"
    ])


def cmd_eval_pose(args) -> int:
    import numpy as np

    from ntuhr_faces import datasets
    from ntuhr_faces.errors import FacesError

    model = _load_model(args)
    if model.pose is None:
        _fail("the model has no pose stage")
    try:
        data = datasets.load_cmu_pose(args.data)
    except FacesError as exc:
        _fail(str(exc))
    data = [(u, p, g) for u, p, g in data if p in model.pose.views]
    if not data:
        _fail(f"{args.data} holds no images of the model's views {list(model.pose.views)}")
    seen = set(model.provenance.get("trained_on", {}).get("pose", {}).get("cmu_subjects", []))
    t0 = time.perf_counter()
    pred = model.pose.predict([g for _, _, g in data])
    dt = time.perf_counter() - t0
    ok = np.array([p == q for (_, p, _), q in zip(data, pred, strict=True)])
    unseen = np.array([u not in seen for u, _, _ in data])
    result = {
        "accuracy": float(ok.mean()),
        "n_test": int(len(data)),
        "accuracy_unseen_subjects": float(ok[unseen].mean()) if unseen.any() else None,
        "n_unseen": int(unseen.sum()),
        "ms_per_face": 1000.0 * dt / len(data),
        "views": list(model.pose.views),
    }
    return _emit(args, result, [
        f"pose accuracy {result['accuracy']:.3f} on {len(data)} images "
        f"({result['n_unseen']} of subjects the model never saw: {result['accuracy_unseen_subjects']})"
    ])


def cmd_track(args) -> int:
    import cv2

    from ntuhr_faces import datasets
    from ntuhr_faces.errors import FacesError
    from ntuhr_faces.sequence import SKIN_METHODS, is_grey, otb_scores, track_sequence

    if (args.sequence is None) == (args.frames is None) or (args.frames is None) != (args.truth is None):
        _fail("give either an OTB folder SEQUENCE or both --frames and --truth")
    try:
        if args.sequence is not None:
            paths, truth = datasets.load_otb(args.sequence)
        else:
            paths, truth = datasets.load_sequence(args.frames, args.truth)
    except (FacesError, OSError, ValueError) as exc:
        _fail(str(exc))
    if truth is None or len(truth) == 0:
        _fail(f"{args.truth} holds no boxes")
    n = min(len(paths), len(truth))
    if len(paths) != len(truth):
        _log(f"{len(paths)} frames but {len(truth)} truth boxes: using the first {n}")
    frames = [cv2.imread(str(p), cv2.IMREAD_COLOR) for p in paths[:n]]
    bad = [str(p) for p, f in zip(paths, frames, strict=False) if f is None]
    if bad:
        _fail(f"cannot read frame {bad[0]}")
    grey = is_grey(frames[0])
    if grey and args.method in SKIN_METHODS:
        _fail(f"--method {args.method} needs colour and the sequence is grey: use --method adaptive")
    if grey:
        _log("grey video: the colour histograms fall back to intensity")
    skin = detector = None
    if args.method in SKIN_METHODS or args.method == "adaptive":
        # skin methods: the model's skin Gaussian; adaptive: its face detector re-estimates the size
        if args.model is not None:
            model = _load_model(args)
        else:
            from ntuhr_faces.face_model import FaceModel, default_model_path

            path = default_model_path()
            model = FaceModel.load(path) if path.is_file() else None
            if model is None and args.method == "adaptive":
                _log(f"no face model at {path}: the box size is not re-estimated by the face detector")
        if args.method in SKIN_METHODS:
            from ntuhr_faces.skin import SkinModel

            skin = model.skin if model is not None else SkinModel()
        else:
            detector = model.face if model is not None else None
    try:
        res = track_sequence(frames, truth[0], skin, args.method, detector=detector)
    except (FacesError, ValueError) as exc:
        _fail(str(exc))
    result = {
        **otb_scores(res.boxes, truth[:n]),
        "fps": res.fps,
        "n_frames": n,
        "method": args.method,
        "frame_size": [int(frames[0].shape[1]), int(frames[0].shape[0])],
        "grey": grey,
    }
    return _emit(args, result, [
        f"success rate {result['success_rate']:.3f}, success AUC {result['success_auc']:.3f}, "
        f"precision@20px {result['precision_20px']:.3f} at {result['fps']:.0f} fps ({args.method}, {n} frames)"
    ])


def cmd_enrol(args) -> int:
    import numpy as np

    from ntuhr_faces.datasets import IMAGE_SUFFIXES, read_gray
    from ntuhr_faces.errors import FacesError
    from ntuhr_faces.face_model import default_model_path

    model = _load_model(args)
    if not args.crops.is_dir():
        _fail(f"crops folder {args.crops} does not exist")
    files = sorted(p for p in args.crops.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        _fail(f"{args.crops} holds no images")
    try:
        crops = [read_gray(p) for p in files]
        views = model.enrol(args.name, crops, np.random.default_rng(args.seed))
    except FacesError as exc:
        _fail(str(exc))
    out = args.out or args.model or default_model_path()
    model.save(out)
    result = {"model": str(out), "name": args.name, "crops": len(crops),
              "views": {v: views.count(v) for v in sorted(set(views))},
              "identities": model.identities.names}
    return _emit(args, result, [f"enrolled {args.name} from {len(crops)} crops into {out}"])


def cmd_gallery(args) -> int:
    import numpy as np

    from ntuhr_faces.errors import FacesError
    from ntuhr_faces.face_model import default_model_path
    from ntuhr_faces.gallery import enrol_gallery, parse_gallery

    try:
        gallery = parse_gallery(args.entries)
    except FacesError as exc:
        _fail(str(exc))
    for entry in gallery.absent:
        _log(f"skipped {entry!r}: no such shared data (NTUHR_DATA)")
    if not gallery.people:
        _fail("the gallery names no photos")
    model = _load_model(args)
    try:
        report = enrol_gallery(model, gallery, np.random.default_rng(args.seed))
    except FacesError as exc:
        _fail(str(exc))
    if not report.used:
        _fail(f"no face found in any photo of {', '.join(gallery.names)}")
    out = args.out or args.model or default_model_path()
    model.save(out)
    result = {"model": str(out), "enrolled": {n: len(v) for n, v in report.used.items()},
              "rejected": report.rejected, "absent": list(gallery.absent),
              "identities": model.identities.names, "seconds": round(report.seconds, 2)}
    return _emit(args, result, [f"enrolled {report.summary()} into {out} in {report.seconds:.1f} s"])


def cmd_info(args) -> int:
    from ntuhr_faces.errors import ModelFormatError
    from ntuhr_faces.face_model import default_model_path, read_header

    path = args.model or default_model_path()
    try:
        header = read_header(path)
    except ModelFormatError as exc:
        _fail(str(exc))
    return _emit(args, {"model": str(path), **header}, [json.dumps(header, indent=2, sort_keys=True)])
