"""`coquad show`: look at queries. One query: its view with the text, the target's amodal outline
(yellow), its visible part filled, and the landmark outlined (cyan). A whole scene: an HTML
gallery of every query, standalone (thumbnails inlined as JPEG), to open in any browser without a
network."""

from __future__ import annotations

import base64
import html
from pathlib import Path

import numpy as np

from coquad.dataset import Dataset, DatasetError
from coquad.errors import CoquadError
from coquad.io import atomic_write_text, check_output_file, check_output_folder, rle_decode, write_png

TARGET_RGB = (255, 210, 0)
LANDMARK_RGB = (0, 220, 255)


class ShowError(CoquadError):
    """A query or scene that cannot be drawn."""


def draw_outline(img: np.ndarray, mask: np.ndarray, rgb: tuple, thickness: int = 2) -> None:
    import cv2

    cs, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(img, cs, -1, rgb, thickness)


def jpeg_data_uri(img_rgb: np.ndarray, width: int, quality: int = 82) -> str:
    """A `data:` URL of an RGB image as a JPEG `width` pixels wide (for pages that need no files)."""
    import cv2

    h, w = img_rgb.shape[:2]
    interp = cv2.INTER_AREA if width < w else cv2.INTER_NEAREST
    small = cv2.resize(np.ascontiguousarray(img_rgb), (width, max(1, round(h * width / w))), interpolation=interp)
    ok, buf = cv2.imencode(".jpg", small[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ShowError("could not encode a JPEG thumbnail")
    return "data:image/jpeg;base64," + base64.b64encode(buf.tobytes()).decode()


def render_query(ds: Dataset, scene_key: str, query_id: str) -> tuple[np.ndarray, dict]:
    """The annotated query view (uint8 RGB) and the query's record (text and truth)."""
    import cv2

    sc, ann = ds.scene(scene_key), ds.annotations(scene_key)
    q = next((q for q in sc.queries() if q.query_id == query_id), None)
    if q is None:
        raise ShowError(f"{scene_key}: no query {query_id!r}")
    t = ann.truth.queries[query_id]
    img = sc.query_view_rgb(q.agent, q.view).copy()
    m = ann.query_masks_rle(query_id)
    amodal, visible = rle_decode(m["amodal"]), rle_decode(m["visible"])
    overlay = img.copy()
    overlay[visible] = (0.45 * overlay[visible] + 0.55 * np.array(TARGET_RGB)).astype(np.uint8)
    img = overlay
    draw_outline(img, amodal, TARGET_RGB)
    if t.landmark_id is not None:
        try:
            inst = ann.query_view_instance_map(q.agent, q.view)
            draw_outline(img, inst == t.landmark_id, LANDMARK_RGB)
        except Exception:  # older datasets have no query-view instance maps: no landmark drawn
            pass
    H, W = img.shape[:2]
    bar = np.full((34, W, 3), 20, np.uint8)
    cv2.putText(bar, q.text[:90], (6, 23), cv2.FONT_HERSHEY_SIMPLEX, 0.6 * W / 640, (255, 255, 255), 1, cv2.LINE_AA)
    rec = {
        "query_id": q.query_id,
        "agent": q.agent,
        "view": q.view,
        "text": q.text,
        "kind": t.kind,
        "relation": t.relation,
        "relation_type": t.relation_type,
        "target_id": t.target_id,
        "landmark_id": t.landmark_id,
        "num_distractors": t.num_distractors,
        "visible_fraction": t.visible_fraction,
        "family": (t.parse or {}).get("family"),
        "phrasing": (t.parse or {}).get("phrasing"),
        "negated": bool((t.parse or {}).get("negated")),
    }
    return np.concatenate([bar, img], axis=0), rec


def show(data: str | Path, scene_key: str, out: str | Path, query_id: str | None = None) -> Path:
    ds = Dataset(data)
    if scene_key not in ds.scene_keys:
        raise ShowError(f"{data}: no scene {scene_key!r} (scenes: {', '.join(ds.scene_keys)})")
    out = Path(out)
    if query_id is not None:
        if out.suffix.lower() != ".png":
            check_output_folder(out, inputs=(ds.root,))
            out = out / f"{scene_key.replace('/', '_')}_{query_id}.png"
        check_output_file(out, option="--out")
        img, _ = render_query(ds, scene_key, query_id)
        write_png(out, img)
        return out
    return gallery(ds, scene_key, out)


def gallery(ds: Dataset, scene_key: str, out_dir: Path, max_width: int = 320) -> Path:
    """index.html with every query of the scene, images inlined as PNG data URLs."""

    out_dir = Path(out_dir)
    if out_dir.suffix.lower() == ".html":
        target = check_output_file(out_dir)
    else:
        target = check_output_folder(out_dir, inputs=(ds.root,)) / "index.html"
        check_output_file(target)
    sc = ds.scene(scene_key)
    qs = sc.queries()
    if not qs:
        raise ShowError(f"{scene_key}: no queries to show")
    cards = []
    families: set[str] = set()
    for q in qs:
        try:
            img, rec = render_query(ds, scene_key, q.query_id)
        except DatasetError as e:
            raise ShowError(str(e)) from None
        # thumbnails only (the masks themselves are never JPEG): keeps a 100-query page ~2 MB
        uri = jpeg_data_uri(img, max_width, 82)
        rel = ("not " if rec["negated"] else "") + (rec["relation"] or "")
        tags = f"{rec['kind']} · {rec['relation_type']}" + (f" · {rel}" if rec["relation"] else "")
        if rec["family"]:
            tags += f" · family {rec['family']} ({rec['phrasing']} phrasing)"
        classes = f"{rec['kind']} {rec['relation_type']} {rec['phrasing'] or ''}".strip()
        if rec["family"]:
            classes += f" fam-{rec['family']}"
            families.add(rec["family"])
        cards.append(
            f'<figure class="{classes}"><img src="{uri}" alt="{html.escape(q.text)}">'
            f"<figcaption><b>{html.escape(q.text)}</b><br><small>{html.escape(q.query_id)} · {tags} · "
            f"{rec['num_distractors']} distractor(s) · visible {rec['visible_fraction']:.0%}</small>"
            f"</figcaption></figure>"
        )
    st = {k: v for k, v in sc.info.query_stats.items() if k != "phrasing"}  # families: on each card
    head = (
        f"<h1>{html.escape(scene_key)}: {len(qs)} queries</h1><p>{html.escape(str(st))}</p>"
        "<p>Yellow outline: the target's amodal mask (official truth); yellow fill: its visible part; "
        "cyan: the landmark.</p>"
        "<p>Show: <button onclick=\"f('')\">all</button> <button onclick=\"f('local')\">local</button> "
        "<button onclick=\"f('cooperative')\">cooperative</button> <button onclick=\"f('view-dependent')\">"
        "view-dependent</button> <button onclick=\"f('none')\">attribute-only</button> "
        "<button onclick=\"f('seen')\">seen phrasing</button> "
        "<button onclick=\"f('unseen')\">unseen phrasing</button></p>"
    )
    if families:
        head += (
            "<p>Phrasing family: "
            + " ".join(
                f"<button onclick=\"f('fam-{html.escape(n)}')\">{html.escape(n)}</button>" for n in sorted(families)
            )
            + "</p>"
        )
    page = (
        "<!doctype html><html><head><meta charset='utf-8'><title>coquad queries "
        + html.escape(scene_key)
        + "</title><style>body{font-family:sans-serif;margin:1em;background:#fafafa}figure{display:inline-block;"
        "width:" + str(max_width) + "px;margin:6px;vertical-align:top;background:#fff;padding:4px;"
        "box-shadow:0 1px 3px #aaa}img{width:100%}figcaption{font-size:13px}</style>"
        "<script>function f(c){for(const e of document.querySelectorAll('figure'))"
        "e.style.display=(!c||e.classList.contains(c))?'inline-block':'none'}</script></head><body>"
        + head
        + "\n".join(cards)
        + "</body></html>\n"
    )
    atomic_write_text(target, page)
    return target
