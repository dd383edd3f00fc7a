"""The query-view order: the one numbering of a scene's query views shared by the exporter (which
writes them as evaluation cameras) and the mask adapters (which read masks rendered at them).

The order, the camera names and the files are in docs/BASELINES.md §2 ("The export", "Running a mask
method on coquad data").
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from coquad.dataset import Camera, Query, Scene, view_name
from coquad.errors import CoquadError
from coquad.geometry import SE3, Sim3

#: Folder (inside an export) of the query views' evaluation cameras, and its manifest.
QUERY_VIEWS_DIR = "query_views"
QUERY_VIEWS_MANIFEST = "query_views.json"
QUERY_VIEWS_FORMAT = "coquad-query-views/1"
#: The order of an export's cameras, one `AGENT VIEW` per line (`coquad adapt --view-order`).
VIEW_ORDER_FILE = "view_order.txt"


class QueryViewError(CoquadError):
    """A query view that does not exist, a malformed view-order file, a transform that is missing."""


def camera_name(index: int) -> str:
    """`frame_{j+1:05d}`: the name of evaluation camera j (the LERF naming the mask methods parse);
    its view number in the methods' file names is n = j + 1."""
    return f"frame_{index + 1:05d}"


def query_view_index(scene: Scene) -> dict[tuple[str, str], int]:
    """(agent, view) → j: agents in order (A, B, …), each agent's views v000, v001, … in order."""
    out, k = {}, 0
    for a in scene.agents:
        for v in range(scene.info.agents[a].num_query_views):
            out[(a, view_name(v))] = k
            k += 1
    return out


def query_view_source(scene: Scene, agent: str, view: str) -> Path:
    """The public image of a query view: `agent_<X>/query_views/rgb/<view>.png`."""
    return scene.agent_dir(agent) / "query_views" / "rgb" / f"{view}.png"


@dataclass(frozen=True)
class QueryViewCamera:
    """One evaluation camera: a query view of `agent`, posed in the exported map's frame."""

    index: int  # j, the position in the export (0-based); the name carries j + 1
    agent: str  # the agent that asks from this view
    view: str  # "v003" ↔ agent_<agent>/query_views/rgb/v003.png
    T_L_C: SE3  # camera-to-map, in the exported agent's local frame, metres, OpenCV axes
    camera: Camera  # the asking agent's intrinsics
    queries: tuple[Query, ...]  # the queries asked from this view (queries.json order)
    moved: bool  # True when the pose went through a submission's transform

    @property
    def name(self) -> str:
        return camera_name(self.index)


def transform_between(scene: Scene, T_to_A: dict[str, Sim3], src: str, dst: str) -> Sim3 | None:
    """`S_dst←src = T_dst_to_A⁻¹ ∘ T_src_to_A`, which moves a view of `src` into `L<dst>` (None when
    src is dst: the pose is used as is). B's view into A's frame: `T_B_to_A`; A's into B's: its
    inverse."""
    if src == dst:
        return None
    for a in (src, dst):
        if a != "A" and a not in T_to_A:
            raise QueryViewError(f"{scene.key}: no transform T_{a}_to_A given for agent {a}'s query views")
    if dst == "A":
        return T_to_A[src]
    if src == "A":
        return T_to_A[dst].inverse()
    return T_to_A[dst].inverse() @ T_to_A[src]


def query_view_cameras(
    scene: Scene, agent: str, T_to_A: dict[str, Sim3] | None = None
) -> tuple[list[QueryViewCamera], list[Query]]:
    """The evaluation cameras of the query views answered with `agent`'s map, and the queries
    left without one.

    Without `T_to_A` only `agent`'s own views (their `T_L_C` unchanged); with it (agent →
    `T_<Y>_to_A`, A's may be left out) every agent's, a view of Y moved into `L<agent>` by
    `transform_between` (`Sim3.apply_to_pose`: centre `s R c + t`, rotation `R R_C`: a camera has
    no size). Cameras are in `query_view_index` order, agents without a camera skipped.
    """
    if agent not in scene.info.agents:
        raise QueryViewError(f"{scene.key}: no agent {agent!r} (agents: {', '.join(scene.agents)})")
    agents = scene.agents if T_to_A is not None else [agent]
    S_to_X = {} if T_to_A is None else {a: transform_between(scene, T_to_A, a, agent) for a in agents}
    by_view: dict[tuple[str, str], list[Query]] = {}
    for q in scene.queries():
        by_view.setdefault((q.agent, q.view), []).append(q)
    cams: list[QueryViewCamera] = []
    for a in agents:
        n_views = scene.info.agents[a].num_query_views
        traj = scene.query_view_poses(a) if n_views else None
        for v in range(n_views):
            view = view_name(v)
            T = traj.pose(v)
            S = S_to_X.get(a)
            cams.append(
                QueryViewCamera(
                    len(cams),
                    a,
                    view,
                    T if S is None else S.apply_to_pose(T),
                    scene.camera(a),
                    tuple(by_view.pop((a, view), ())),
                    S is not None,
                )
            )
    left = [q for q in scene.queries() if (q.agent, q.view) in by_view]
    for q in left:
        if q.agent in agents:  # a view the scene does not have: a broken queries.json
            n = scene.info.agents[q.agent].num_query_views
            raise QueryViewError(
                f"{scene.dir / 'queries.json'}: query {q.query_id!r} asks from view "
                f"{q.view!r} of agent {q.agent}, which has {n} query view(s)"
            )
    return cams, left


# --------------------------------------------------------------------------- view_order.txt


def format_view_order(scene_key: str, views: list[tuple[str, str]]) -> str:
    """The text of `view_order.txt`: a comment, then one `AGENT VIEW` per camera, in camera order."""
    return (
        f"# query views of {scene_key} in the order of the cameras frame_00001, frame_00002, ... of this "
        "export\n# (coquad adapt ... --view-order this file)\n" + "".join(f"{a} {v}\n" for a, v in views)
    )


def write_view_order(path: str | Path, scene_key: str, views: list[tuple[str, str]]) -> Path:
    path = Path(path)
    path.write_text(format_view_order(scene_key, views), encoding="utf-8")
    return path


def read_view_order(path: str | Path, scene: Scene) -> dict[tuple[str, str], int]:
    """`--view-order FILE`: the method's view order, one `AGENT VIEW` (e.g. `B v003`) per line,
    `#` comments and blank lines skipped → {(agent, view): j}."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise QueryViewError(f"{path}: cannot read the view order ({getattr(e, 'strerror', None) or e})") from None
    known = query_view_index(scene)
    idx: dict[tuple[str, str], int] = {}
    for ln, line in enumerate(text.splitlines(), 1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        m = re.fullmatch(r"([A-Z])[\s/,_]+(v\d{3})", s)
        if not m or (m.group(1), m.group(2)) not in known:
            raise QueryViewError(f"{path}:{ln}: expected 'AGENT VIEW' of a query view of {scene.key}, got {s!r}")
        idx[(m.group(1), m.group(2))] = len(idx)
    return idx
