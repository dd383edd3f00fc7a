"""Markdown reports with plots for `coquad calibrate` (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coquad.io import atomic_write_bytes, atomic_write_text


def _fig_to_png(fig, path: Path) -> None:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _fmt(v, nd=2):
    return "—" if v is None else f"{v:.{nd}f}"


def _stats_row(name: str, st: dict, nd: int = 2) -> str:
    return f"| {name} | " + " | ".join(_fmt(st[k], nd) for k in ("mean", "rms", "median", "max")) + " |"


def extrinsic_report(out: Path, result_json: dict, coarse: dict | None, name: str = "extrinsic") -> Path:
    """`<name>.md` + `<name>_residuals.png` (residual histograms, translation and rotation)."""
    plt = _plt()
    per = result_json["per_frame"]
    used = np.array([p["used"] for p in per], bool)
    tmm = np.array([p["trans_mm"] for p in per])
    rdeg = np.array([p["rot_deg"] for p in per])
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
    ax[0].hist([tmm[used], tmm[~used]], bins=40, stacked=True, label=["used", "rejected"], color=["C0", "C3"])
    ax[0].set_xlabel("translation residual (mm)")
    ax[1].hist([rdeg[used], rdeg[~used]], bins=40, stacked=True, label=["used", "rejected"], color=["C0", "C3"])
    ax[1].set_xlabel("rotation residual (deg)")
    ax[0].legend()
    for a in ax:
        a.set_ylabel("frames")
    _fig_to_png(fig, out / f"{name}_residuals.png")
    plt.close(fig)
    s = result_json["residuals"]
    X, Y = result_json["X_T_C_O"], result_json["Y_T_B_P"]
    lines = [
        "# Camera-to-marker extrinsic",
        "",
        f"- X = T_C_O (optical frame → camera marker body): t = {np.round(X['translation'], 5).tolist()} m, "
        f"q_xyzw = {np.round(X['rotation_xyzw'], 6).tolist()}",
        f"- Y = T_B_P (board pattern → board marker body): t = {np.round(Y['translation'], 5).tolist()} m, "
        f"q_xyzw = {np.round(Y['rotation_xyzw'], 6).tolist()}",
        f"- clock offset used: δ = {1e3 * result_json['delta_s']:.2f} ms (t_mocap = t_camera + δ)"
        + (
            f"; coarse cross-correlation {1e3 * coarse['delta_s']:.2f} ms (peak r = {coarse['ncc_peak']:.3f})"
            if coarse
            else ""
        ),
        f"- linear initialisation: {result_json['init_method']}; refinement: {result_json['refinement'].get('loss')} "
        f"on {result_json['refinement'].get('residual_kind')}",
        f"- frames: {s['frames']} with board pose and MoCap, {s['used']} used",
        "",
        "| residual (used frames) | mean | RMS | median | max |",
        "|---|---|---|---|---|",
        _stats_row("translation (mm)", s["trans_mm"]),
        _stats_row("rotation (deg)", s["rot_deg"], 3),
    ]
    if "reproj_px" in s:
        lines.append(_stats_row("corner reprojection RMS (px)", s["reproj_px"]))
    lines += [
        "",
        "Linear solvers (median residual on the RANSAC inliers):",
        "",
        "| method | trans (mm) | rot (deg) |",
        "|---|---|---|",
    ]
    for m, c in result_json["candidates"].items():
        if "error" in c:
            lines.append(f"| {m} | failed: {c['error']} | |")
        else:
            lines.append(f"| {m} | {c['trans_mm_median']:.2f} | {c['rot_deg_median']:.3f} |")
    if result_json["refinement"].get("std"):
        sd = result_json["refinement"]["std"]
        lines += ["", "Standard deviations (Gauss–Newton): " + ", ".join(f"{k} {v:.3g}" for k, v in sd.items())]
    lines += [
        "",
        *[f"- {n}" for n in result_json.get("notes", [])],
        "",
        f"![residual histograms]({name}_residuals.png)",
        "",
    ]
    p = out / f"{name}.md"
    atomic_write_text(p, "\n".join(lines))
    return p


def sync_report(out: Path, sync_json: dict, coarse, fine: dict | None) -> Path:
    """`sync.md` + `sync_xcorr.png` (correlation curve, fine cost) + `sync_traces.png`."""
    plt = _plt()
    n = 2 if fine else 1
    fig, ax = plt.subplots(1, n, figsize=(5 * n, 3.5), squeeze=False)
    ax[0, 0].plot(1e3 * coarse.lags_s, coarse.ncc)
    ax[0, 0].axvline(1e3 * coarse.delta_s, color="C3", ls="--")
    ax[0, 0].set_xlabel("δ (ms)")
    ax[0, 0].set_ylabel("normalised cross-correlation")
    if fine:
        ax[0, 1].plot(1e3 * np.asarray(fine["curve_delta_s"]), fine["curve_cost"])
        ax[0, 1].axvline(1e3 * fine["delta_s"], color="C3", ls="--")
        ax[0, 1].set_xlabel("δ (ms)")
        ax[0, 1].set_ylabel("robust pose-consistency cost")
    _fig_to_png(fig, out / "sync_xcorr.png")
    plt.close(fig)
    tr = coarse.traces
    fig, a = plt.subplots(figsize=(10, 3))
    a.plot(tr["t"], np.degrees(tr["camera"]), label="camera ‖ω‖", lw=1)
    a.plot(tr["t"], np.degrees(tr["mocap_aligned"]), label="MoCap ‖ω‖ at t + δ", lw=1)
    a.set_xlabel("camera time from start (s)")
    a.set_ylabel("angular speed (deg/s)")
    a.legend()
    _fig_to_png(fig, out / "sync_traces.png")
    plt.close(fig)
    c = sync_json["coarse"]
    lines = [
        "# Clock offset",
        "",
        f"- **δ = {1e3 * sync_json['delta_s']:.2f} ms** (t_mocap = t_camera + δ), from {sync_json['method']}",
        f"- coarse (cross-correlation of ‖ω‖, source: {sync_json['camera_signal']}): {1e3 * c['delta_s']:.2f} ms, "
        f"peak r = {c['ncc_peak']:.3f}, best r outside the peak = {c['second_peak']:.3f}, "
        f"confidence {c['confidence']:.2f}, curvature σ ≈ {1e3 * c['std_s']:.1f} ms",
    ]
    if fine:
        lines.append(
            f"- fine (pose consistency, {fine['frames']} frames): {1e3 * fine['delta_s']:.2f} ms"
            + (" — **at the search-window edge: widen it**" if fine["at_window_edge"] else "")
        )
    if sync_json.get("trigger"):
        t = sync_json["trigger"]
        lines.append(
            f"- trigger check: {t['events']} events, max |residual| {_fmt(t['max_abs_ms'])} ms, mean "
            f"{_fmt(t['mean_ms'])} ms, limit one frame = {t['frame_period_ms']:.1f} ms: "
            f"**{'PASS' if t['passed'] else 'FAIL'}**"
        )
    lines += ["", "![cross-correlation](sync_xcorr.png)", "", "![aligned angular speeds](sync_traces.png)", ""]
    p = out / "sync.md"
    atomic_write_text(p, "\n".join(lines))
    return p
