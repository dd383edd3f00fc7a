"""Recordings → dataset format 1: a calibrated capture → a real scene (`import_capture`), query
masks drawn in CVAT / LabelMe → that scene's queries (`import_annotations`); docs/CALIBRATION.md, Import.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coquad.errors import CoquadError


class CaptureImportError(CoquadError):
    """A capture or annotation file that cannot be turned into a scene."""


def _agent_inputs(root: Path, a: dict, agent: str):
    from calibration.readers import read_image_folder

    def rp(k):
        v = a.get(k)
        return None if v is None else (Path(v) if Path(v).is_absolute() else root / v)

    if a.get("bag"):
        return "bag", rp("bag"), a.get("image_topic", "image")
    if not a.get("images"):
        raise CaptureImportError(f"capture agent {agent}: needs 'images' (folder) or 'bag'")
    return "folder", read_image_folder(rp("images"), rp("timestamps")), None


def _calibration(d: Path, agent: str) -> tuple[np.ndarray, float]:
    """X and δ of one agent from DIR/extrinsic.json, δ from DIR/sync.json when there is one."""
    from calibration.inputs import read_extrinsic, read_sync_delta
    from coquad.errors import CoquadError

    try:
        e = read_extrinsic(d / "extrinsic.json")
        delta = read_sync_delta(d / "sync.json") if (d / "sync.json").is_file() else e.delta_s
    except CoquadError as err:
        raise CaptureImportError(f"agent {agent}: {err}") from None
    return e.X, delta


@dataclass(frozen=True)
class ImportedScene:
    """What `import_capture` wrote: per agent (mapping frames, query views, frames without a reference pose)."""

    key: str
    root: Path
    agents: dict[str, tuple[int, int, int]]
    has_depth: bool

    def summary(self) -> str:
        parts = [
            f"{ag}: {f} mapping frames, {q} query views, {n} frames without a reference pose"
            for ag, (f, q, n) in self.agents.items()
        ]
        return f"scene {self.key} → {self.root} ({'; '.join(parts)}; depth {'present' if self.has_depth else 'absent'})"


def import_capture(
    capture: str | Path,
    calib: dict[str, Path],
    out: str | Path,
    split: str,
    scene: str,
    stride: int = 1,
    query_every: int = 10,
    local_frame: str = "first",
    max_gap_s: float = 0.025,
    overwrite: bool = False,
    progress: bool = False,
) -> ImportedScene:
    """Write one real scene (source "real") from a capture and each agent's calibration.

    World W = the MoCap frame. Each camera becomes an agent; its frames get `T_W_C = T_M_C(t + δ) · X`
    (`calibration.poses.reference_poses`); frames without a reference pose are left out (and
    counted); every `query_every`-th kept frame is held out as a query view (views are not
    mapping frames, docs/FORMAT.md §8.5), so masks can be drawn on them later. The local frame
    L_X is the agent's first mapping pose (`local_frame="first"`, an odometry frame starting at
    identity) or the MoCap frame. A capture without depth still gets `depth/NNNNNN.png` for
    every frame (the format requires them): all-zero (0 = invalid, docs/FORMAT.md §8.4), and the
    scene declares only the `rgb` track; masks2d and instance maps are all-zero (no segments).
    """
    from calibration.inputs import read_camera, read_capture
    from calibration.poses import reference_poses
    from calibration.readers import iter_bag_images, read_poses
    from coquad.dataset import AgentInfo, SceneInfo, SceneTruth, SceneWriter, write_manifest
    from coquad.geometry import SE3, Sim3
    from coquad.io import Trajectory, read_depth_m

    root, cap = read_capture(capture)
    agents = cap["agents"]
    missing = sorted(set(agents) - set(calib))
    if missing:
        raise CaptureImportError(f"no --calib for agent(s) {', '.join(missing)} (give AGENT=DIR for each)")
    extra = sorted(set(calib) - set(agents))
    if extra:
        raise CaptureImportError(f"--calib for agent(s) {', '.join(extra)} that the capture lacks")
    if "A" not in agents:
        raise CaptureImportError("the capture must have an agent A (the reference)")
    if stride < 1 or query_every < 0:
        raise CaptureImportError("--stride must be ≥ 1 and --query-every ≥ 0")
    mocap = cap.get("mocap") or {}
    where = Path(capture) if Path(capture).is_file() else Path(capture) / "capture.json"
    if not mocap.get("path"):
        raise CaptureImportError(f"{where}: mocap.path missing (the MoCap log to import)")
    for ag in sorted(agents):
        for k in ("intrinsics", "camera_body"):
            if not agents[ag].get(k):
                raise CaptureImportError(f"{where}: agents.{ag}.{k} missing")
    mpath = Path(mocap["path"])
    mpath = mpath if mpath.is_absolute() else root / mpath
    plan, size, fps = {}, None, []
    for ag in sorted(agents):
        a = agents[ag]
        cam = read_camera(Path(a["intrinsics"]) if Path(a["intrinsics"]).is_absolute() else root / a["intrinsics"])
        if size is None:
            size = (cam.width, cam.height)
        elif size != (cam.width, cam.height):
            raise CaptureImportError(
                f"agent {ag}: image size {cam.width}×{cam.height} differs from agent A's "
                f"{size[0]}×{size[1]} (a scene has one image size)"
            )
        kind, src, topic = _agent_inputs(root, a, ag)
        if kind == "bag":
            frames = list(iter_bag_images(src, topic))
            stamps = np.array([t for t, _ in frames])
            order = np.argsort(stamps, kind="stable")
            frames = [frames[i] for i in order]
            stamps = stamps[order]
            get = (lambda fr: lambda i: fr[i][1])(frames)
        else:
            stamps = src.stamps
            get = src.read
        body = read_poses(mpath, mocap.get("format", "auto"), a["camera_body"], max_gap_s)
        X, delta = _calibration(calib[ag], ag)
        ref = reference_poses(body, stamps, X, delta, max_gap_s)
        keep = np.nonzero(ref.valid)[0][::stride]
        if len(keep) < 2:
            raise CaptureImportError(f"agent {ag}: only {len(keep)} frames have a reference pose")
        is_q = np.zeros(len(keep), bool)
        if query_every:
            is_q[query_every - 1 :: query_every] = True
        depth_dir = None
        if a.get("depth"):
            depth_dir = Path(a["depth"]) if Path(a["depth"]).is_absolute() else root / a["depth"]
        names = src.names if kind == "folder" else None
        plan[ag] = dict(
            cam=cam,
            get=get,
            ref=ref,
            keep=keep,
            is_q=is_q,
            depth=depth_dir,
            names=names,
            n_invalid=int((~ref.valid).sum()),
            reasons=ref.summary()["invalid"],
        )
        if len(stamps) > 1:
            fps.append(1.0 / float(np.median(np.diff(stamps))))
    W, H = size
    has_depth = all(p["depth"] is not None for p in plan.values())
    infos, S_W_L = {}, {}
    with SceneWriter(out, split, scene, overwrite=overwrite) as w:
        for ag, p in plan.items():
            ref, keep, is_q = p["ref"], p["keep"], p["is_q"]
            w.write_camera(ag, p["cam"])
            mf, qv = keep[~is_q], keep[is_q]
            T_W_C = ref.T_M_O
            if local_frame == "first":
                T0 = T_W_C[mf[0]]
                S = Sim3(1.0, T0[:3, :3], T0[:3, 3])
            else:
                S = Sim3.identity()
            S_W_L[ag] = S
            Linv = S.inverse()

            def traj(idx, world):
                poses = [SE3(T_W_C[i][:3, :3], T_W_C[i][:3, 3]) for i in idx]
                if not world:
                    poses = [Linv.apply_to_pose(q) for q in poses]
                return Trajectory.from_poses(ref.stamps[idx], poses)

            w.write_poses(ag, traj(mf, False), traj(mf, True))
            it = enumerate(mf)
            if progress:
                from tqdm import tqdm

                it = tqdm(list(it), desc=f"import {ag}", unit="frame", leave=False)
            zeros16 = np.zeros((H, W), np.uint16)
            for k, i in it:
                rgb = p["get"](int(i))
                if rgb.shape[:2] != (H, W):
                    raise CaptureImportError(
                        f"agent {ag}: frame {i} is {rgb.shape[1]}×{rgb.shape[0]}, camera.json says {W}×{H}"
                    )
                if p["depth"] is not None:
                    stem = Path(p["names"][i]).stem if p["names"] else f"{i:06d}"
                    dp = p["depth"] / f"{stem}.png"
                    if not dp.is_file():
                        raise CaptureImportError(f"agent {ag}: depth image {dp} missing")
                    depth = read_depth_m(dp, p["cam"].depth_scale)
                else:
                    depth = np.full((H, W), np.nan, np.float32)  # written as 0 = invalid
                w.write_frame(ag, k, rgb, depth, zeros16, zeros16)
            if len(qv):
                w.write_query_view_poses(ag, traj(qv, False), traj(qv, True))
                for v, i in enumerate(qv):
                    w.write_query_view(ag, v, p["get"](int(i)))
            infos[ag] = AgentInfo(len(mf), len(qv))
        w.write_queries([])
        w.write_truth(SceneTruth(S_W_L, [], {}))
        extra = {
            "generator": "calibration.importer",
            "world": "MoCap frame",
            "local_frame": local_frame,
            "depth": "present" if has_depth else "absent (all-zero = invalid PNGs)",
            "frames_without_reference_pose": {ag: p["reasons"] for ag, p in plan.items()},
        }
        info = SceneInfo(
            split,
            scene,
            "real",
            W,
            H,
            infos,
            tracks=["rgbd-posed", "rgb"] if has_depth else ["rgb"],
            fps=float(np.median(fps)) if fps else 30.0,
            extra=extra,
        )
        w.close(info)
    write_manifest(out)
    return ImportedScene(
        f"{split}/{scene}",
        Path(out),
        {ag: (i.num_frames, i.num_query_views, plan[ag]["n_invalid"]) for ag, i in infos.items()},
        has_depth,
    )


# --------------------------------------------------------------------------- annotations


_VIEW_RE = re.compile(r"(?:agent_([A-Z])/(?:.*/)?|(?:^|/)([A-Z])[_-])?(v\d{3})\.[A-Za-z]+$")


def _mask_from_segmentation(seg, H: int, W: int, where: str) -> np.ndarray:
    """The boolean H×W mask of a COCO segmentation (polygons or RLE), every value checked first:
    pycocotools hangs on NaN or huge polygon coordinates and reads whatever a corrupt RLE says."""
    from pycocotools import mask as mask_utils

    from coquad.io import IOFormatError, rle_to_coco

    if isinstance(seg, list):
        if not seg or not all(isinstance(p, list) and len(p) >= 6 and len(p) % 2 == 0 for p in seg):
            raise CaptureImportError(f"{where}: segmentation: polygons must be lists of ≥ 3 x, y points")
        for p in seg:
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in p):
                raise CaptureImportError(f"{where}: segmentation: polygon coordinates must be numbers")
            xy = np.asarray(p, dtype=np.float64).reshape(-1, 2)
            # a point far outside the image is a wrong unit or a corrupt export, not a drawing
            if not np.all(np.isfinite(xy)) or np.any(np.abs(xy - [W / 2, H / 2]) > [1.5 * W, 1.5 * H]):
                raise CaptureImportError(
                    f"{where}: segmentation: polygon point outside the image ({W}×{H}) or not finite"
                )
        rle = mask_utils.merge(mask_utils.frPyObjects(seg, H, W))
    elif isinstance(seg, dict):
        try:
            rle = rle_to_coco(seg, f"{where}: segmentation", expected_size=(H, W))
        except IOFormatError as e:
            raise CaptureImportError(str(e)) from None
    else:
        raise CaptureImportError(f"{where}: segmentation must be polygons or an RLE")
    return mask_utils.decode(rle).astype(bool)


def _int_field(v, where: str, field: str) -> int:
    """An integer attribute: an int, an integral float or a decimal string (CVAT writes its
    attributes as text); anything else, a bool included, is refused."""
    if isinstance(v, bool):
        raise CaptureImportError(f"{where}: {field} must be an integer, got {v!r}")
    if isinstance(v, int):
        return v
    if isinstance(v, float) and v.is_integer():
        return int(v)
    if isinstance(v, str) and re.fullmatch(r"\s*-?\d{1,18}\s*", v):
        return int(v)
    raise CaptureImportError(f"{where}: {field} must be an integer, got {v!r}")


def _str_field(v, where: str, field: str, default: str | None = None) -> str | None:
    if v is None:
        return default
    if not isinstance(v, str):
        raise CaptureImportError(f"{where}: {field} must be a string, got {type(v).__name__}")
    return v


@dataclass(frozen=True)
class ImportedQueries:
    """What `import_annotations` wrote: `added` queries into scene `key`, `total` queries there now."""

    key: str
    root: Path
    added: int
    total: int

    def summary(self) -> str:
        return f"{self.added} queries imported into {self.key} ({self.total} in all) → {self.root}"


def import_annotations(
    dataset: str | Path, scene_key: str, coco_path: str | Path, replace: bool = False
) -> ImportedQueries:
    """Give a finished scene the queries drawn on its query views (COCO JSON from CVAT / LabelMe).

    One annotation per query target mask, on a query view image (`agent_X/query_views/rgb/vNNN.png`,
    `X_vNNN.png` or `vNNN.png`); `attributes.text` (or `query`, `description`, `caption`) holds the
    referring text; `attributes.mask` = "visible" marks the visible part of a query whose amodal
    mask is another annotation with the same `attributes.query_id`; a single mask serves as both.
    The queries are added to the scene's (or replace them, `replace`). Every annotation of the
    export is checked first; then queries.json, gt.json, the masks and the manifest's entries are
    written by `coquad.dataset.write_scene_queries` as one unit (a kill leaves the old scene or
    the new one, whole).
    """
    from coquad.clikit import resolve_scenes
    from coquad.dataset import (
        Dataset,
        DatasetError,
        Instance,
        Query,
        QueryTruth,
        SceneTruth,
        check_query_masks,
        write_scene_queries,
    )
    from coquad.io import IOFormatError, read_json

    try:
        ds = Dataset(dataset)
        scene_key = resolve_scenes(ds.scene_keys, scene_key, str(ds.root), option="--scene")[0]  # S1 or real/S1
        sc = ds.scene(scene_key)
        ann = ds.annotations(scene_key)
        truth = ann.truth
        coco = read_json(coco_path)
    except (DatasetError, IOFormatError) as e:
        raise CaptureImportError(str(e)) from None
    # every check on every input first: nothing is written until the whole export is good
    if not isinstance(coco, dict) or not all(isinstance(coco.get(k), list) for k in ("images", "annotations")):
        raise CaptureImportError(f"{coco_path}: not a COCO JSON (needs 'images' and 'annotations' lists)")
    if not isinstance(coco.get("categories", []), list):
        raise CaptureImportError(f"{coco_path}: 'categories' must be a list")
    H, W = sc.info.height, sc.info.width
    cats = {}
    for i, c in enumerate(coco.get("categories", [])):
        if isinstance(c, dict) and isinstance(c.get("id"), (int, str)) and not isinstance(c.get("id"), bool):
            cats[c["id"]] = _str_field(c.get("name"), f"{coco_path}: categories[{i}]", "name", "object")
    images = {}
    single = sc.agents[0] if len(sc.agents) == 1 else None
    for i, im in enumerate(coco["images"]):
        if not isinstance(im, dict):
            raise CaptureImportError(f"{coco_path}: images[{i}] must be an object")
        iid = im.get("id")
        if not isinstance(iid, (int, str)) or isinstance(iid, bool):
            raise CaptureImportError(f"{coco_path}: images[{i}]: 'id' must be an integer or a string")
        if iid in images:
            raise CaptureImportError(f"{coco_path}: images[{i}]: image id {iid!r} listed twice")
        fn = _str_field(im.get("file_name"), f"{coco_path}: images[{i}]", "file_name", "").replace("\\", "/")
        m = _VIEW_RE.search(fn)
        if not m:
            raise CaptureImportError(
                f"{coco_path}: image {fn!r} is not a query view (name it vNNN.png, "
                "X_vNNN.png or agent_X/query_views/rgb/vNNN.png)"
            )
        agent = m.group(1) or m.group(2) or single
        if agent is None or agent not in sc.agents:
            raise CaptureImportError(
                f"{coco_path}: image {fn!r}: cannot tell which agent (scene has {', '.join(sc.agents)})"
            )
        view = m.group(3)
        if int(view[1:]) >= sc.info.agents[agent].num_query_views:
            raise CaptureImportError(f"{coco_path}: image {fn!r}: agent {agent} has no query view {view}")
        if (im.get("width"), im.get("height")) not in ((W, H), (None, None)):
            raise CaptureImportError(
                f"{coco_path}: image {fn!r} is {im.get('width')}×{im.get('height')}, scene is {W}×{H}"
            )
        images[iid] = (agent, view)
    groups: dict[str, dict] = {}
    for n, a in enumerate(coco["annotations"]):
        if not isinstance(a, dict):
            raise CaptureImportError(f"{coco_path}: annotations[{n}] must be an object")
        aid = a.get("id", n)
        if not isinstance(aid, (int, str)) or isinstance(aid, bool):
            raise CaptureImportError(f"{coco_path}: annotations[{n}]: 'id' must be an integer or a string")
        where = f"{coco_path}: annotation {aid}"
        img = a.get("image_id")
        if not isinstance(img, (int, str)) or isinstance(img, bool) or img not in images:
            raise CaptureImportError(f"{where}: unknown image_id {img!r}")
        agent, view = images[img]
        attr = a.get("attributes")
        attr = {} if attr is None else attr
        if not isinstance(attr, dict):
            raise CaptureImportError(f"{where}: attributes must be an object")
        # CVAT exports an attribute nobody set as "": the same as leaving it out
        attr = {k: v for k, v in attr.items() if not (isinstance(v, str) and not v.strip())}
        text = None
        for k, v in (*((k, attr.get(k)) for k in ("text", "query", "description")), ("caption", a.get("caption"))):
            field = k if k == "caption" else f"attributes.{k}"
            text = text or _str_field(v, where, field)
        qid = attr.get("query_id")
        if qid is None:
            qid = f"{agent}-{view}-{aid:03d}" if isinstance(aid, int) else f"{agent}-{view}-{aid}"
        elif isinstance(qid, bool) or not isinstance(qid, (int, str)):
            raise CaptureImportError(f"{where}: attributes.query_id must be a string")
        qid = str(qid)
        mask = _mask_from_segmentation(a.get("segmentation"), H, W, where)
        kind = _str_field(attr.get("mask"), where, "attributes.mask", "amodal").lower()
        if kind not in ("amodal", "visible"):
            raise CaptureImportError(f"{where}: attributes.mask must be 'amodal' or 'visible', got {kind!r}")
        cat = a.get("category_id")
        g = groups.setdefault(
            qid,
            {
                "agent": agent,
                "view": view,
                "text": None,
                "amodal": None,
                "visible": None,
                "instance": (attr.get("instance_id", a.get("track_id", aid)), where),
                "category": cats.get(cat, "object") if isinstance(cat, (int, str)) else "object",
                "attr": (attr, where),
            },
        )
        if (g["agent"], g["view"]) != (agent, view):
            raise CaptureImportError(f"{where}: query {qid} spans two images")
        if g[kind] is not None:
            raise CaptureImportError(f"{where}: query {qid} has two {kind} masks")
        g[kind] = mask
        if text:
            g["text"] = text
    queries = [] if replace else list(sc.queries())
    qtruth = {} if replace else dict(truth.queries)
    instances = {i.id: i for i in ([] if replace else truth.instances)}
    taken = {q.query_id for q in queries}
    masks = {}
    for qid, g in groups.items():
        if qid in taken:
            raise CaptureImportError(f"{coco_path}: query {qid} already exists in {scene_key} (use --replace)")
        if not g["text"] or not g["text"].strip():
            raise CaptureImportError(f"{coco_path}: query {qid} has no referring text (attributes.text)")
        amodal = g["amodal"] if g["amodal"] is not None else g["visible"]
        visible = g["visible"] if g["visible"] is not None else amodal
        try:  # the id pattern, a non-empty amodal mask, visible ⊆ amodal (SceneWriter's checks)
            amodal, visible = check_query_masks(qid, amodal, visible)
        except DatasetError as e:
            raise CaptureImportError(f"{coco_path}: {e}") from None
        at, where = g["attr"]
        iid = _int_field(g["instance"][0], g["instance"][1], "instance_id")
        instances.setdefault(iid, Instance(iid, g["category"]))
        kind = _str_field(at.get("kind"), where, "attributes.kind", "local")
        rtype = _str_field(at.get("relation_type"), where, "attributes.relation_type", "none")
        if kind not in ("local", "cooperative") or rtype not in ("view-dependent", "view-independent", "none"):
            raise CaptureImportError(
                f"{where}: query {qid}: kind must be local|cooperative and relation_type "
                "view-dependent|view-independent|none"
            )
        landmark = at.get("landmark_id")
        distractors = _int_field(at.get("num_distractors", 0), where, "attributes.num_distractors")
        if distractors < 0:
            raise CaptureImportError(f"{where}: attributes.num_distractors must be ≥ 0")
        queries.append(Query(qid, g["agent"], g["view"], g["text"]))
        qtruth[qid] = QueryTruth(
            qid,
            iid,
            kind,
            rtype,
            _str_field(at.get("relation"), where, "attributes.relation"),
            None if landmark is None else _int_field(landmark, where, "attributes.landmark_id"),
            distractors,
            float(visible.sum() / amodal.sum()),
            {"target": g["category"]},
        )
        masks[qid] = (amodal, visible)
    try:  # checks everything again, then queries.json, gt.json, masks and manifest as one unit
        write_scene_queries(
            dataset, scene_key, queries, SceneTruth(truth.S_W_L, list(instances.values()), qtruth), masks
        )
    except DatasetError as e:
        raise CaptureImportError(str(e)) from None
    return ImportedQueries(scene_key, Path(dataset), len(groups), len(queries))
