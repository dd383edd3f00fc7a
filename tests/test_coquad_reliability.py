"""Bad input and faults against the core commands (issue 18): each root cause refused with one
line and exit 2, nothing written or changed; kills leave the old state or the new one, whole."""

import json
import os
import shutil
import signal
import struct
import subprocess
import sys
import time
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_refused, run_cli

from coquad import limits
from coquad.dataset import Dataset, write_manifest
from coquad.evaluate import Evaluator
from coquad.io import rle_encode, write_png
from coquad.sanity import reference_submission
from coquad.submission import MethodInfo, load_submission, write_submission


@pytest.fixture
def oracle(toy_root, tmp_path):
    return reference_submission(toy_root, tmp_path / "oracle", "oracle")


def _edit_json(path: Path, fn) -> Path:
    obj = json.loads(path.read_text())
    fn(obj)
    path.write_text(json.dumps(obj))
    return path


def _qid(obj, key="sim/T0"):
    return next(iter(obj["scenes"][key]["referring"]["fused"]))


def _evaluate(data, sub, out, *extra):
    return ["evaluate", "--data", data, "--submission", sub, "--out", out, "--quiet", *extra]


# --------------------------------------------------------------------------- 4: one results folder = one run


def _pair(out: Path):
    return (out / "results.json").read_bytes(), (out / "per_query.csv").read_bytes()


def test_results_folder_is_replaced_whole_at_every_fault(toy_root, oracle, tmp_path, monkeypatch):
    """Fail the k-th file-system step of writing into an existing results folder, for every k:
    the folder holds the old pair or the new pair, never one of each."""
    import coquad.io as cio

    perturbed = reference_submission(toy_root, tmp_path / "pert", "perturbed")
    out = tmp_path / "R"
    assert run_cli(*_evaluate(toy_root, oracle, out)).returncode == 0
    old = _pair(out)
    ds = Dataset(toy_root)
    with load_submission(perturbed) as sub:
        ev = Evaluator(ds, sub)
        ev.load().evaluate().accumulate()
    real = {n: getattr(cio, n) for n in ("os",)}
    steps = []

    class Boom(Exception):
        pass

    def count(name, fn):
        def wrapped(*a, **k):
            steps.append(name)
            if len(steps) == fail_at[0]:
                raise Boom(name)
            return fn(*a, **k)

        return wrapped

    # the steps: temporary files replaced into the new folder, then the exchange of folders
    monkeypatch.setattr(cio.os, "replace", count("replace", real["os"].replace))
    monkeypatch.setattr(cio, "_exchange", count("exchange", cio._exchange))
    fail_at = [0]
    ev.write(out)
    n_steps = len(steps)
    new = _pair(out)
    assert new != old and n_steps >= 3
    for k in range(1, n_steps + 1):
        fail_at[0] = k
        shutil.rmtree(out)
        assert run_cli(*_evaluate(toy_root, oracle, out)).returncode == 0
        old = _pair(out)
        steps.clear()
        with pytest.raises(Boom):
            ev.write(out)
        assert _pair(out) in (old, new)
        assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".R")) == []


def test_results_folder_survives_kills_and_concurrent_runs(toy_root, oracle, tmp_path):
    perturbed = reference_submission(toy_root, tmp_path / "pert", "perturbed")
    out = tmp_path / "R"
    assert run_cli(*_evaluate(toy_root, oracle, out)).returncode == 0
    old = _pair(out)
    news = set()
    for delay in (0.4, 0.8, 1.2, 1.6, 2.0, 3.0):
        p = subprocess.Popen(
            [sys.executable, "-m", "coquad", *map(str, _evaluate(toy_root, perturbed, out))],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        time.sleep(delay)
        p.send_signal(signal.SIGKILL)
        p.wait()
        pair = _pair(out)
        assert pair == old or json.loads(pair[0])["method"]["name"] == "reference-perturbed"
        if pair != old:
            news.add(pair)
            res = json.loads(pair[0])
            # the csv is the one of that results.json: same number of amodal fused rows
            n = res["missing"]["queries_per_setting"]["fused"]
            assert pair[1].decode().count(",fused,amodal,") == n
    # two evaluations into one folder at once: both succeed, the folder is one run's pair
    procs = [
        subprocess.Popen([sys.executable, "-m", "coquad", *map(str, _evaluate(toy_root, s, out))])
        for s in (oracle, perturbed)
    ]
    assert [p.wait() for p in procs] == [0, 0]
    pair = _pair(out)
    res = json.loads(pair[0])
    n = sum(res["missing"]["queries_per_setting"].values())
    assert pair[1].decode().count(",amodal,") == n
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_evaluate_refuses_to_replace_a_folder_that_is_not_results(toy_copy, oracle, tmp_path):
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "paper.tex").write_text("mine")
    assert_refused(_evaluate(toy_copy, oracle, notes), notes, toy_copy, names=[str(notes), "not an earlier results"])
    assert_refused(_evaluate(toy_copy, oracle, toy_copy), toy_copy, names=["overlaps the input"])
    assert_refused(_evaluate(toy_copy, oracle, oracle / "R"), oracle, names=["overlaps the input"])
    f = tmp_path / "file"
    f.write_text("x")
    assert_refused(_evaluate(toy_copy, oracle, f), f, names=[str(f), "not a folder"])
    assert_refused(_evaluate(toy_copy, oracle, f / "R"), f, names=["not a folder"])


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_evaluate_refuses_a_read_only_out(toy_root, oracle, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        assert_refused(_evaluate(toy_root, oracle, ro / "R"), ro, names=["not writable"])
    finally:
        ro.chmod(0o700)


# --------------------------------------------------------------------------- 5: repeated scenes


def test_repeated_scene_is_scored_once(toy_root, tmp_path):
    sub = reference_submission(toy_root, tmp_path / "p", "perturbed")
    runs = {}
    for spec in ("T0", "T0,sim/T0,T0"):
        out = tmp_path / spec.replace(",", "_").replace("/", "-")
        assert run_cli(*_evaluate(toy_root, sub, out, "--scenes", spec)).returncode == 0
        runs[spec] = json.loads((out / "results.json").read_text())
    a, b = runs["T0"], runs["T0,sim/T0,T0"]
    assert b["dataset"]["scenes"] == ["sim/T0"]
    assert a["splits"] == b["splits"]
    ds = Dataset(toy_root)
    with load_submission(sub) as s:
        ev = Evaluator(ds, s, ["sim/T0", "sim/T0"])
        assert ev.scene_keys == ["sim/T0"]


# --------------------------------------------------------------------------- 6: undefined metrics


def test_zero_true_translation_is_undefined_for_that_scene_only(toy_copy, tmp_path):
    """Agents sharing one local frame (as with --local-frame mocap): T-dir undefined, with the
    reason; every other metric of the scene and every other scene scored; exit 0."""
    gt = toy_copy / "annotations" / "sim" / "T0" / "gt.json"
    obj = json.loads(gt.read_text())
    obj["S_W_LB"] = obj["S_W_LA"]
    obj.pop("T_B_to_A", None)
    # B's local poses must then be B's world poses in A's local frame
    from coquad.geometry import Sim3
    from coquad.io import Trajectory, read_tum, write_tum

    S = Sim3.from_json(obj["S_W_LA"]).inverse()
    for name, world in (("poses.txt", "poses_world.txt"),):
        W = read_tum(gt.parent / "agent_B" / world)
        loc = Trajectory.from_poses(W.stamps, [S.apply_to_pose(p) for p in W.poses()])
        write_tum(toy_copy / "sim" / "T0" / "agent_B" / name, loc)
    gt.write_text(json.dumps(obj))
    write_manifest(toy_copy)
    sub = reference_submission(toy_copy, tmp_path / "p", "perturbed")
    out = tmp_path / "R"
    r = run_cli(*_evaluate(toy_copy, sub, out))
    assert r.returncode == 0, r.stderr
    res = json.loads((out / "results.json").read_text())
    t0, t1 = res["scenes"]["sim/T0"]["registration"], res["scenes"]["sim/T1"]["registration"]
    assert t0["tdir_deg"] is None and "direction is undefined" in t0["undefined"]["tdir_deg"]
    assert t0["rot_deg"] == pytest.approx(2.0, abs=1e-6)  # the perturbation, still scored
    assert t1["tdir_deg"] is not None and "undefined" not in t1
    assert res["splits"]["sim"]["registration"]["tdir_deg"]["num_undefined"] == 1
    assert res["splits"]["sim"]["registration"]["tdir_deg"]["mean"] == pytest.approx(t1["tdir_deg"])
    assert "sim/T0" in res["missing"]["undefined_metrics"]


# --------------------------------------------------------------------------- 7: bombs


def _zip_submission(src: Path, zpath: Path, extra=()) -> Path:
    with zipfile.ZipFile(zpath, "w", zipfile.ZIP_DEFLATED) as z:
        for p in sorted(src.rglob("*")):
            if p.is_file():
                z.write(p, p.relative_to(src).as_posix())
        for name, data in extra:
            z.writestr(name, data)
    return zpath


def test_zip_bomb_is_refused_before_expanding(toy_root, oracle, tmp_path):
    bomb = _zip_submission(oracle, tmp_path / "bomb.zip", [("pad.bin", b"\0" * (64 << 20))])
    assert bomb.stat().st_size < 1 << 20
    t = time.perf_counter()
    err = assert_refused(["validate-submission", bomb, "--data", toy_root], tmp_path, names=["pad.bin", "zip bomb"])
    assert time.perf_counter() - t < 30, err


def test_zip_members_sharing_data_are_refused(toy_root, oracle, tmp_path):
    z = _zip_submission(oracle, tmp_path / "s.zip", [("a.bin", os.urandom(4096)), ("b.bin", os.urandom(4096))])
    data = bytearray(z.read_bytes())
    # point b.bin's central-directory entry at a.bin's local header (the overlapping-member trick)
    with zipfile.ZipFile(z) as zf:
        off_a = zf.getinfo("a.bin").header_offset
    i = data.find(b"PK\x01\x02")
    while i >= 0:
        n = struct.unpack("<H", data[i + 28 : i + 30])[0]
        if data[i + 46 : i + 46 + n] == b"b.bin":
            data[i + 42 : i + 46] = struct.pack("<I", off_a)
        i = data.find(b"PK\x01\x02", i + 4)
    z.write_bytes(bytes(data))
    assert_refused(["validate-submission", z, "--data", toy_root], tmp_path, names=["share their data"])


def _png_header_only(w: int, h: int) -> bytes:
    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d))

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
    idat = zlib.compress(b"\0" * 64)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def _png_corrupt_pixels() -> bytes:
    """A 64×48 PNG whose chunks all pass their CRC but whose pixel data does not inflate."""

    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d))

    idat = bytearray(zlib.compress(np.random.default_rng(0).bytes(48 * 65)))
    idat[10:30] = b"\xff" * 20
    ihdr = struct.pack(">IIBBBBB", 64, 48, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", bytes(idat)) + chunk(b"IEND", b"")


def _png_inflate_bomb() -> bytes:
    """A 64×48 header over 200 MB of pixel data, compressed to ~200 kB."""

    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d))

    ihdr = struct.pack(">IIBBBBB", 64, 48, 8, 0, 0, 0, 0)
    idat = zlib.compress(b"\0" * (200 << 20), 9)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


@pytest.mark.parametrize(
    "png,expect",
    [
        (lambda: _png_header_only(30000, 30000), "30000×30000"),
        (_png_corrupt_pixels, "does not inflate"),
        (_png_inflate_bomb, "inflates beyond"),
    ],
    ids=["huge header", "corrupt pixels", "inflate bomb"],
)
def test_bad_png_masks_are_refused_before_decoding(png, expect, toy_root, oracle, tmp_path):
    (oracle / "huge.png").write_bytes(png())
    _edit_json(
        oracle / "submission.json",
        lambda o: o["scenes"]["sim/T0"]["referring"]["fused"].__setitem__(_qid(o), "huge.png"),
    )
    out = tmp_path / "R"
    err = assert_refused(_evaluate(toy_root, oracle, out), oracle, names=["huge.png", expect])
    assert not out.exists(), err
    r = run_cli("validate-submission", oracle, "--data", toy_root)
    assert r.returncode == 2 and "huge.png" in r.stdout and "Traceback" not in r.stderr


# --------------------------------------------------------------------------- 8: valid means scores


def _rgb_submission(toy_root, out, positions_fn):
    from coquad.io import Trajectory, write_tum

    ds = Dataset(toy_root)
    scenes = {}
    out.mkdir(parents=True, exist_ok=True)
    for key in ds.scene_keys:
        sc = ds.scene(key)
        trajs = {}
        for a in sc.agents:
            tr = sc.poses(a)
            pos = positions_fn(tr.positions.copy())
            rel = f"{key.replace('/', '_')}_{a}.txt"
            write_tum(out / rel, Trajectory(tr.stamps[: len(pos)], pos, tr.quats_xyzw[: len(pos)]))
            trajs[a] = rel
        scenes[key] = {"registration": {"trajectories": trajs}}
    write_submission(out, MethodInfo("rgb", track="rgb"), scenes)
    return out


@pytest.mark.parametrize(
    "name,edit,expect",
    [
        ("huge scale", lambda o: o["scenes"]["sim/T0"]["registration"]["T_B_to_A"].update(scale=1e300), "scale"),
        ("tiny scale", lambda o: o["scenes"]["sim/T0"]["registration"]["T_B_to_A"].update(scale=1e-300), "scale"),
        (
            "far translation",
            lambda o: o["scenes"]["sim/T0"]["registration"]["T_B_to_A"].update(translation=[1e300, 0, 0]),
            "translation",
        ),
    ],
)
def test_what_validates_scores(name, edit, expect, toy_root, oracle, tmp_path):
    _edit_json(oracle / "submission.json", edit)
    r = run_cli("validate-submission", oracle, "--data", toy_root)
    assert r.returncode == 2 and expect in r.stdout, r.stdout + r.stderr
    assert_refused(_evaluate(toy_root, oracle, tmp_path / "R"), oracle, tmp_path, names=[expect])


@pytest.mark.parametrize("name,positions,expect", [("1e308", lambda p: p + 1e308, "beyond")])
def test_rgb_track_trajectories_that_cannot_be_read_are_invalid(name, positions, expect, toy_root, tmp_path):
    sub = _rgb_submission(toy_root, tmp_path / "s", positions)
    r = run_cli("validate-submission", sub, "--data", toy_root)
    assert r.returncode == 2 and expect in r.stdout and "Traceback" not in r.stderr, r.stdout + r.stderr
    assert_refused(_evaluate(toy_root, sub, tmp_path / "R"), sub, tmp_path, names=[expect])


@pytest.mark.parametrize(
    "name,positions,expect",
    [
        ("two poses", lambda p: p[:2], "at least 3"),
        ("one point", lambda p: np.zeros_like(p), "one point or on one line"),
        ("one line", lambda p: np.outer(np.arange(len(p)), [1.0, 2.0, 0.5]), "one point or on one line"),
    ],
)
def test_rgb_track_trajectories_that_cannot_be_fitted_are_failed_registrations(
    name, positions, expect, toy_root, tmp_path
):
    """Too few or degenerate poses are the method's failure (docs/METRICS.md §1.5.1): reported by
    validate-submission, not refused; scored as the worst rotation and direction."""
    import json

    sub = _rgb_submission(toy_root, tmp_path / "s", positions)
    r = run_cli("validate-submission", sub, "--data", toy_root)
    assert r.returncode == 0 and expect in r.stdout and "scored as failed registrations" in r.stdout, r.stdout
    assert run_cli(*_evaluate(toy_root, sub, tmp_path / "R")).returncode == 0
    reg = json.loads((tmp_path / "R" / "results.json").read_text())["scenes"]["sim/T0"]["registration"]
    assert reg["rot_deg"] == 180.0 and reg["tdir_deg"] == 180.0 and reg["scale_err"] is None


# --------------------------------------------------------------------------- 11: one line, never a traceback


def _nested(depth):
    return "[" * depth + "]" * depth


BAD_SUBMISSION_TEXT = {
    "deep nesting": (lambda t: t.rstrip()[:-1] + ', "x": ' + _nested(100000) + "}", "nested deeper"),
    "400-digit integer": (lambda t: t.replace('"scale": 1.0', '"scale": ' + "9" * 400), "digits"),
    "duplicate query id": (None, "duplicate key"),
    "not UTF-8": (lambda t: t.replace("oracle", "or\udcffacle"), "UTF-8"),
}


@pytest.mark.parametrize("name", sorted(BAD_SUBMISSION_TEXT))
def test_malformed_submission_text_is_one_line(name, toy_root, oracle, tmp_path):
    fn, expect = BAD_SUBMISSION_TEXT[name]
    p = oracle / "submission.json"
    text = p.read_text()
    if name == "duplicate query id":
        obj = json.loads(text)
        q = _qid(obj)
        fused = json.dumps(obj["scenes"]["sim/T0"]["referring"]["fused"])
        text = text.replace(
            fused[1:-1], fused[1:-1] + f', "{q}": ' + json.dumps(obj["scenes"]["sim/T0"]["referring"]["fused"][q])
        )
        assert text.count(f'"{q}"') >= 2
        p.write_text(text)
    elif name == "not UTF-8":
        p.write_bytes(text.replace("oracle", "or").encode() + b"\xff")
    else:
        p.write_text(fn(text))
    for args in (["validate-submission", oracle, "--data", toy_root], _evaluate(toy_root, oracle, tmp_path / "R")):
        assert_refused(args, oracle, tmp_path / "R", names=["submission.json", expect])


# the toy views are 48×64 (h×w)
RLE_EDITS = {
    "counts above 2^32": ({"size": [48, 64], "counts": [2**40, 1]}, "integers in 0"),
    "ragged size": ({"size": [48, [64]], "counts": "abc"}, "'size'"),
    "string size": ({"size": ["48", "64"], "counts": "abc"}, "'size'"),
    "huge size": ({"size": [10**6, 10**6], "counts": "0"}, "beyond the image limit"),
    "long counts": ({"size": [48, 64], "counts": "1" * 20000}, "longer than"),
    "counts a dict": ({"size": [48, 64], "counts": {"a": 1}}, "'counts'"),
    "garbage string": ({"size": [48, 64], "counts": "\x00\x01zz"}, "RLE"),
    "negative runs": ({"size": [48, 64], "counts": "4?5"}, "RLE"),
}


@pytest.mark.parametrize("name", sorted(RLE_EDITS))
def test_malformed_rle_is_one_line(name, toy_root, oracle, tmp_path):
    rle, expect = RLE_EDITS[name]
    _edit_json(
        oracle / "submission.json", lambda o: o["scenes"]["sim/T0"]["referring"]["fused"].__setitem__(_qid(o), rle)
    )
    r = run_cli("validate-submission", oracle, "--data", toy_root)
    assert r.returncode == 2 and expect in r.stdout and "Traceback" not in r.stderr, r.stdout + r.stderr
    assert_refused(_evaluate(toy_root, oracle, tmp_path / "R"), oracle, names=["referring.fused", expect])


MATRIX_EDITS = {
    "ragged matrix": ([[1, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], "matrix"),
    "string matrix": ([["1", "0", "0", "0"], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], "matrix row 0"),
    "not a list": ("eye(4)", "matrix"),
}


@pytest.mark.parametrize("name", sorted(MATRIX_EDITS))
def test_malformed_matrices_and_lenient_types_are_refused(name, toy_root, oracle, tmp_path):
    m, expect = MATRIX_EDITS[name]
    _edit_json(
        oracle / "submission.json",
        lambda o: o["scenes"]["sim/T0"]["registration"].__setitem__("T_B_to_A", {"matrix": m}),
    )
    r = run_cli("validate-submission", oracle, "--data", toy_root)
    assert r.returncode == 2 and expect in r.stdout and "T_B_to_A" in r.stdout, r.stdout + r.stderr


@pytest.mark.parametrize(
    "field,value",
    [("rotation_xyzw", ["0", "0", "0", "1"]), ("translation", [True, False, True]), ("translation", [[1], 2, 3])],
)
def test_strings_and_booleans_are_not_numbers(field, value, toy_root, oracle, tmp_path):
    """14: numpy would turn "1" and true into 1.0; a submission must give numbers."""
    _edit_json(
        oracle / "submission.json",
        lambda o: o["scenes"]["sim/T0"]["registration"]["T_B_to_A"].__setitem__(field, value),
    )
    r = run_cli("validate-submission", oracle, "--data", toy_root)
    assert r.returncode == 2 and f"{field} must be a list of" in r.stdout, r.stdout + r.stderr
    assert_refused(_evaluate(toy_root, oracle, tmp_path / "R"), oracle, names=[field])


def _bad_zips(oracle: Path, tmp: Path) -> dict:
    good = _zip_submission(oracle, tmp / "good.zip")
    raw = good.read_bytes()
    out = {}
    out["truncated"] = (raw[: len(raw) // 2], "zip")
    crc = bytearray(raw)
    i = crc.find(b"PK\x03\x04")
    n, e = struct.unpack("<HH", crc[i + 26 : i + 30])
    crc[i + 30 + n + e + 5] ^= 0xFF  # a byte of the first member's data
    out["CRC fails"] = (bytes(crc), "corrupt")
    enc = bytearray(raw)
    j = enc.find(b"PK\x01\x02")
    while j >= 0:
        enc[j + 8] |= 1  # the encryption flag in the central directory
        j = enc.find(b"PK\x01\x02", j + 4)
    out["encrypted"] = (bytes(enc), "encrypted")
    dup = tmp / "dup.zip"
    with zipfile.ZipFile(dup, "w") as z:
        z.writestr("submission.json", (oracle / "submission.json").read_text())
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            z.writestr("submission.json", '{"format": "coquad-submission/1"}')
    out["two submission.json"] = (dup.read_bytes(), "appears twice")
    longname = tmp / "long.zip"
    with zipfile.ZipFile(longname, "w") as z:
        z.writestr("submission.json", (oracle / "submission.json").read_text())
        z.writestr("a" * 300 + ".png", b"x")
    out["over-long name"] = (longname.read_bytes(), "over-long name")
    lying = bytearray(raw)
    j = lying.find(b"PK\x01\x02")
    lying[j + 24 : j + 28] = struct.pack("<I", 3)  # the first member claims 3 bytes uncompressed
    out["size-lying"] = (bytes(lying), "")
    return out


@pytest.mark.parametrize(
    "name", ["truncated", "CRC fails", "encrypted", "two submission.json", "over-long name", "size-lying"]
)
def test_broken_zips_are_one_line(name, toy_root, oracle, tmp_path):
    data, expect = _bad_zips(oracle, tmp_path)[name]
    z = tmp_path / "bad.zip"
    z.write_bytes(data)
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    os.environ["TMPDIR"] = str(tmpdir)
    try:
        assert_refused(["validate-submission", z, "--data", toy_root], z, names=[str(z), expect])
    finally:
        del os.environ["TMPDIR"]
    assert list(tmpdir.iterdir()) == []  # nothing extracted is left behind


@pytest.mark.parametrize(
    "rel,edit,expect",
    [
        ("sim/T0/scene.json", lambda o: o["image_size"].update(width="wide"), "width"),
        ("sim/T0/scene.json", lambda o: o.update(agents=[1, 2]), "agents"),
        ("sim/T0/scene.json", lambda o: o.update(fps="fast"), "fps"),
        ("sim/T0/queries.json", lambda o: o.append(5), "queries.json"),
        ("sim/T0/agent_B/camera.json", lambda o: o.update(K=[[1, 0], [0, 1, 0], [0, 0, 1]]), "K"),
        ("sim/T0/agent_B/camera.json", lambda o: o.update(distortion="none"), "distortion"),
        ("annotations/sim/T0/gt.json", lambda o: o.update(S_W_LB=3), "S_W_LB"),
        ("annotations/sim/T0/gt.json", lambda o: o.update(instances={"a": 1}), "instances"),
    ],
)
def test_wrong_json_types_in_a_dataset_are_one_line(rel, edit, expect, toy_copy, oracle, tmp_path):
    _edit_json(toy_copy / rel, edit)
    write_manifest(toy_copy)
    r = run_cli("check", toy_copy, "--quiet")
    assert r.returncode == 1 and expect in r.stdout and rel.split("/")[-1] in r.stdout, r.stdout + r.stderr
    assert "Traceback" not in r.stderr
    if "camera.json" not in rel:  # the evaluator reads every other of these files
        err = assert_refused(_evaluate(toy_copy, oracle, tmp_path / "R"), toy_copy, tmp_path, names=[expect])
        assert "T0" in err


# --------------------------------------------------------------------------- 12: SIGTERM


def test_sigterm_during_extraction_leaves_nothing(toy_root, oracle, tmp_path):
    big = [(f"pad/{i}.bin", os.urandom(1 << 20)) for i in range(150)]
    z = _zip_submission(oracle, tmp_path / "big.zip", big)
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    env = dict(os.environ, TMPDIR=str(tmpdir))
    codes = []
    for delay in (0.0, 0.05, 0.15):
        p = subprocess.Popen(
            [sys.executable, "-m", "coquad", "validate-submission", str(z), "--data", str(toy_root)],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        # wait for the extraction to start (its temporary folder appears), then terminate
        t0 = time.perf_counter()
        while not any(tmpdir.iterdir()) and p.poll() is None and time.perf_counter() - t0 < 60:
            time.sleep(0.005)
        time.sleep(delay)
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=60)
        codes.append(p.returncode)
        assert "Traceback" not in err
        assert list(tmpdir.iterdir()) == [], f"left behind after SIGTERM {delay} s into the extraction"
    assert 143 in codes, codes


# --------------------------------------------------------------------------- 13: what was scored is what is hashed


def test_edited_truth_is_refused_and_with_a_flag_recorded(toy_copy, oracle, tmp_path):
    clean = tmp_path / "clean"
    assert run_cli(*_evaluate(toy_copy, oracle, clean)).returncode == 0
    clean_res = json.loads((clean / "results.json").read_text())
    mask = sorted((toy_copy / "annotations" / "sim" / "T0" / "masks").glob("*.json"))[0]
    m = json.loads(mask.read_text())
    m["amodal"] = rle_encode(np.ones(m["amodal"]["size"], bool))
    mask.write_text(json.dumps(m))
    rel = mask.relative_to(toy_copy).as_posix()
    assert run_cli("check", toy_copy, "--quiet").returncode == 1
    assert_refused(_evaluate(toy_copy, oracle, tmp_path / "R"), toy_copy, tmp_path, names=[rel, "manifest"])
    r = run_cli(*_evaluate(toy_copy, oracle, tmp_path / "R", "--allow-modified"))
    assert r.returncode == 0 and rel in r.stderr
    res = json.loads((tmp_path / "R" / "results.json").read_text())
    assert res["dataset"]["modified_files"] == [f"{rel} (sha256 differs from the manifest)"]
    assert res["dataset"]["manifest_sha256"] == clean_res["dataset"]["manifest_sha256"]
    assert res["dataset"]["read_sha256"] != clean_res["dataset"]["read_sha256"]
    assert clean_res["dataset"]["files_read"] == res["dataset"]["files_read"] > 0


# --------------------------------------------------------------------------- 15 / 16: check


@pytest.mark.parametrize(
    "damage", ["8-bit depth", "truncated rgb", "wrong size mask", "last frame only", "corrupt pixels"]
)
def test_check_decodes_every_image(damage, toy_copy):
    ad = toy_copy / "sim" / "T1" / "agent_B"
    n = len(list((ad / "rgb").glob("*.png")))
    size = json.loads((toy_copy / "sim" / "T1" / "scene.json").read_text())["image_size"]
    if damage == "8-bit depth":
        write_png(ad / "depth" / "000002.png", np.zeros((size["height"], size["width"]), np.uint8))
        expect = "depth/000002.png"
    elif damage == "truncated rgb":
        p = ad / "rgb" / "000001.png"
        p.write_bytes(p.read_bytes()[:-40])
        expect = "rgb/000001.png"
    elif damage == "wrong size mask":
        write_png(ad / "masks2d" / "000003.png", np.zeros((5, 7), np.uint16))
        expect = "masks2d/000003.png"
    elif damage == "corrupt pixels":
        p = ad / "query_views" / "rgb" / "v001.png"
        b = bytearray(p.read_bytes())
        i = b.find(b"IDAT")
        (length,) = struct.unpack(">I", b[i - 4 : i])
        b[i + 4 + length // 2] ^= 0x5A  # a pixel byte, and a CRC recomputed so only inflating can tell
        b[i + 4 + length : i + 8 + length] = struct.pack(">I", zlib.crc32(bytes(b[i : i + 4 + length])))
        p.write_bytes(bytes(b))
        expect = "query_views/rgb/v001.png"
    else:
        p = ad / "rgb" / f"{n - 2:06d}.png"
        p.write_bytes(p.read_bytes()[:-40])
        expect = f"rgb/{n - 2:06d}.png"
    write_manifest(toy_copy)  # the manifest matches: only decoding can tell
    r = run_cli("check", toy_copy, "--quiet")
    assert r.returncode == 1 and expect in r.stdout and "Traceback" not in r.stderr, r.stdout + r.stderr
    assert len([ln for ln in r.stdout.splitlines() if ln.startswith("  - ")]) == 1
    q = run_cli("check", toy_copy, "--quiet", "--quick")
    # --quick decodes the first, middle and last image of each folder
    assert q.returncode in (0, 1) and "Traceback" not in q.stderr
    assert (q.returncode == 1) == (expect in q.stdout)


@pytest.mark.parametrize("key", ["sim/../../outside", "../sim/T0", "sim/T0/../T1", "annotations/T0", "/abs/T0"])
def test_manifest_scene_keys_cannot_leave_the_dataset(key, toy_copy, tmp_path):
    _edit_json(toy_copy / "coquad.json", lambda o: o.update(scenes=[key]))
    for args in (["check", toy_copy, "--quiet"], _evaluate(toy_copy, tmp_path / "none", tmp_path / "R")):
        assert_refused(args, toy_copy, tmp_path, names=["coquad.json", "scene key"])


def test_limits_are_documented():
    text = (Path(__file__).parents[1] / "docs" / "FORMAT.md").read_text()
    for name in dir(limits):
        if name.isupper():
            assert f"`{name}`" in text, f"docs/FORMAT.md does not state {name}"


@pytest.mark.parametrize(
    "cmd",
    [
        lambda d, o: ["show", d, "--scene", "T0", "--out", o],
        lambda d, o: ["show", d, "--scene", "T0", "--query", "A-v000-01", "--out", o],
        lambda d, o: ["reference-submission", "--data", d, "--out", o],
        lambda d, o: ["toy", "--out", o],
    ],
    ids=["show gallery", "show query", "reference-submission", "toy"],
)
@pytest.mark.parametrize("where", ["under a file", "the dataset"])
def test_core_commands_refuse_unusable_outputs(cmd, where, toy_copy, tmp_path):
    f = tmp_path / "file.txt"
    f.write_text("x")
    out = f / "out" if where == "under a file" else toy_copy / "sim"
    args = cmd(toy_copy, out)
    if args[0] == "toy" and where == "the dataset":
        args.append("--overwrite")  # a dataset folder is not empty: toy would need --overwrite
        out = toy_copy / "sim" / "T0" / "scene.json"  # and a file is not a folder
        args[2] = out
    assert_refused(args, toy_copy, f, names=[str(out)])
