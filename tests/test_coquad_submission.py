import json
import os
import zipfile

import numpy as np
import pytest
from conftest import run_cli

from coquad.dataset import Dataset
from coquad.io import rle_encode, write_mask_png
from coquad.sanity import reference_submission
from coquad.submission import SubmissionError, load_submission, validate_submission


@pytest.fixture
def oracle_sub(toy_root, tmp_path):
    return reference_submission(toy_root, tmp_path / "sub", "oracle")


def _edit(sub_dir, fn):
    p = sub_dir / "submission.json"
    obj = json.loads(p.read_text())
    fn(obj)
    p.write_text(json.dumps(obj))  # json.dumps writes NaN literally, as a careless writer would
    return sub_dir


def _a_qid(obj):
    return next(iter(obj["scenes"]["sim/T0"]["referring"]["fused"]))


def _set_nan(o):
    o["scenes"]["sim/T0"]["registration"]["T_B_to_A"]["translation"][1] = float("nan")


def _set_scale(o):
    o["scenes"]["sim/T0"]["registration"]["T_B_to_A"]["scale"] = -2.0


def _set_matrix(o):
    o["scenes"]["sim/T0"]["registration"]["T_B_to_A"] = {
        "matrix": [[1, 0.3, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    }


def _set_quat(o):
    o["scenes"]["sim/T0"]["registration"]["T_B_to_A"]["rotation_xyzw"] = [0.5, 0.5, 0.5, 0.9]


def _unknown_scene(o):
    o["scenes"]["sim/S9"] = {}


def _unknown_query(o):
    f = o["scenes"]["sim/T0"]["referring"]["fused"]
    f["no-such-query"] = f[_a_qid(o)]


def _wrong_size(o):
    o["scenes"]["sim/T0"]["referring"]["fused"][_a_qid(o)] = rle_encode(np.ones((10, 10), bool))


def _bad_setting(o):
    o["scenes"]["sim/T0"]["referring"]["C"] = {}


def _bad_rle(o):
    o["scenes"]["sim/T0"]["referring"]["fused"][_a_qid(o)] = {"size": [48, 64], "counts": "zz~~"}


def _escaping_png(o):
    o["scenes"]["sim/T0"]["referring"]["fused"][_a_qid(o)] = "../outside.png"


BAD = {
    "nan": (_set_nan, "scenes.sim/T0.registration.T_B_to_A: translation"),
    "scale": (_set_scale, "scenes.sim/T0.registration.T_B_to_A: scale"),
    "non-orthonormal": (_set_matrix, "non-orthonormal"),
    "quaternion": (_set_quat, "not a unit quaternion"),
    "unknown scene": (_unknown_scene, "scenes.sim/S9: unknown scene"),
    "unknown query": (_unknown_query, "referring.fused.no-such-query: unknown query id"),
    "mask size": (_wrong_size, "mask is 10×10"),
    "setting": (_bad_setting, "referring.C: unknown map setting"),
    "rle": (_bad_rle, "referring.fused."),
    "path": (_escaping_png, "must be relative and inside the submission"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_each_bad_input_is_reported_with_its_location(name, oracle_sub, toy_root, tmp_path):
    fn, where = BAD[name]
    _edit(oracle_sub, fn)
    with load_submission(oracle_sub) as sub:
        rep = validate_submission(sub, Dataset(toy_root))
    assert not rep.ok
    assert any(where in p for p in rep.problems), rep.problems
    r = run_cli("validate-submission", oracle_sub, "--data", toy_root)
    assert r.returncode == 2 and where in r.stdout
    # evaluate: one clear line, non-zero exit, nothing written
    out = tmp_path / "res"
    r = run_cli("evaluate", "--data", toy_root, "--submission", oracle_sub, "--out", out, "--quiet")
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert where in r.stderr
    assert not out.exists()


def test_all_problems_are_reported_not_just_the_first(oracle_sub, toy_root):
    _edit(oracle_sub, lambda o: (_set_scale(o), _unknown_query(o), _wrong_size(o), _unknown_scene(o)))
    with load_submission(oracle_sub) as sub:
        rep = validate_submission(sub, Dataset(toy_root))
    assert len(rep.problems) == 4


def test_valid_submission_and_missing_counts(oracle_sub, toy_root):
    def drop(o):
        del o["scenes"]["sim/T1"]
        q = _a_qid(o)
        del o["scenes"]["sim/T0"]["referring"]["fused"][q]

    _edit(oracle_sub, drop)
    with load_submission(oracle_sub) as sub:
        rep = validate_submission(sub, Dataset(toy_root))
    assert rep.ok, rep.problems
    n1 = len(Dataset(toy_root).scene("sim/T1").queries())
    assert rep.missing_predictions["fused"] == n1 + 1
    assert rep.missing_transforms == ["sim/T1:B"]
    r = run_cli("validate-submission", oracle_sub, "--data", toy_root)
    assert r.returncode == 0 and "missing" in r.stdout


def test_png_masks_inside_the_submission_are_accepted(oracle_sub, toy_root):
    ds = Dataset(toy_root)
    sc = ds.scene("sim/T0")
    m = np.zeros((sc.info.height, sc.info.width), bool)
    m[5:20, 5:30] = True
    write_mask_png(oracle_sub / "masks" / "q.png", m)
    _edit(oracle_sub, lambda o: o["scenes"]["sim/T0"]["referring"]["fused"].__setitem__(_a_qid(o), "masks/q.png"))
    with load_submission(oracle_sub) as sub:
        rep = validate_submission(sub, ds)
    assert rep.ok, rep.problems


def _zip(path, members, links=()):
    with zipfile.ZipFile(path, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
        for name in links:
            info = zipfile.ZipInfo(name)
            info.external_attr = 0o120777 << 16
            z.writestr(info, "/etc/passwd")
    return path


@pytest.mark.parametrize(
    "members, links, msg",
    [
        ({"/abs/submission.json": "{}"}, (), "absolute path"),
        ({"../submission.json": "{}"}, (), "leaves the archive"),
        ({"a/../../x": "{}"}, (), "leaves the archive"),
        ({"submission.json": "{}"}, ("link",), "symbolic link"),
    ],
)
def test_zip_extraction_is_safe(tmp_path, members, links, msg):
    z = _zip(tmp_path / "s.zip", members, links)
    with pytest.raises(SubmissionError, match=msg):
        load_submission(z)
    assert not (tmp_path.parent / "x").exists()


def test_zip_size_is_bounded(tmp_path, monkeypatch):
    import coquad.submission as S

    z = _zip(tmp_path / "s.zip", {"submission.json": "{}", "big.bin": b"\0" * 5000})
    with pytest.raises(SubmissionError, match="exceeds"):
        S._safe_extract(z, tmp_path / "x", max_bytes=1000)


def test_zip_submission_evaluates_like_the_folder(oracle_sub, toy_root, tmp_path):
    z = tmp_path / "sub.zip"
    with zipfile.ZipFile(z, "w") as zf:
        for root, _, files in os.walk(oracle_sub):
            for f in files:
                p = os.path.join(root, f)
                zf.write(p, os.path.relpath(p, oracle_sub))
    with load_submission(z) as sub:
        rep = validate_submission(sub, Dataset(toy_root))
        tmp = sub.root
        assert rep.ok
    assert not tmp.exists()  # the extraction folder is removed on close
