"""Speed of the CoRef-GS CPU rasterizer (methods/corefgs/rasterizer.py), 2 threads.

Scene (as in docs/METHOD.md §4.2): a 4 m cubic room whose six faces are covered with flat
Gaussians (in-plane sigma ≈ 0.6 × spacing, 1 mm thick, opacity ≈ 0.85, random colours), seen
from inside (camera near the centre, ~67° horizontal field of view, looking at a corner region).
Times the median of `--repeat` runs of render() forward and of forward + backward (an L1 loss on
colour and depth, gradients on every Gaussian parameter), plus a Sim(3)-only step (grad on the 7
parameters through transform_gaussians) and the same step compositing a pair list enumerated once
(`enumerate_pairs`, as L_CAA reuses it between iterations: refine.py).

Run:  .venv/bin/python bench/rasterizer.py [--repeat 5] [--sizes 20000 100000] [--threads 2]
docs/METHOD.md §4.2 gives 40–130 ms forward at 160×120 (20k–100k Gaussians) on this machine kind.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time

import numpy as np


def room_gaussians(n: int, half: float = 2.0, seed: int = 0):
    """n flat Gaussians on the faces of the cube [-half, half]³ (tensors, float32)."""
    import torch

    rng = np.random.default_rng(seed)
    spacing = math.sqrt(6 * (2 * half) ** 2 / n)
    face = rng.integers(0, 6, n)
    axis, sign = face // 2, np.where(face % 2 == 0, -1.0, 1.0)
    pts = rng.uniform(-half, half, (n, 3))
    pts[np.arange(n), axis] = sign * half
    # rotation taking the Gaussian's local z (the thin axis) onto the face normal
    quats = np.zeros((n, 4))
    quats[axis == 2] = [1, 0, 0, 0]
    quats[axis == 0] = [math.cos(math.pi / 4), 0, math.sin(math.pi / 4), 0]  # about y: z → x
    quats[axis == 1] = [math.cos(math.pi / 4), -math.sin(math.pi / 4), 0, 0]  # about x: z → y
    scales = np.stack([np.full(n, 0.6 * spacing), np.full(n, 0.6 * spacing), np.full(n, 1e-3)], 1)
    scales[:, :2] *= rng.uniform(0.7, 1.3, (n, 2))
    f = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float32))  # noqa: E731
    return (f(pts), f(quats), f(np.log(scales)), f(np.full(n, math.log(0.85 / 0.15))), f(rng.uniform(0, 1, (n, 3))))


def camera(width: int, height: int):
    from coquad.geometry import SE3, axis_angle_rotation
    from methods.corefgs.rasterizer import Camera

    # camera-to-world: at (0.3, -0.2, 0.1), yawed 35° and pitched 10° so a corner is in view
    R_wc = axis_angle_rotation([0, 1, 0], 35.0) @ axis_angle_rotation([1, 0, 0], -10.0)
    T_W_C = SE3(R_wc, [0.3, -0.2, 0.1])
    f = 0.75 * width
    return Camera(f, f, width / 2, height / 2, width, height, T_W_C.inverse().matrix())


def median_ms(fn, repeat: int) -> tuple[float, float]:
    """Median wall-clock and process-CPU milliseconds of `fn` over `repeat` runs after a warm-up.

    With other jobs on the cores the wall time includes waiting for a core; with one thread the
    CPU time is close to what an idle machine would show.
    """
    fn()  # warm-up (allocator, first-call overheads)
    wall, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return 1000 * statistics.median(wall), 1000 * statistics.median(cpu)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5, help="timed runs per case (median reported)")
    ap.add_argument("--sizes", type=int, nargs="+", default=[20000, 100000], help="Gaussian counts")
    ap.add_argument("--resolutions", nargs="+", default=["160x120", "320x240"], help="WxH list")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)

    # With other jobs on the two cores, libgomp's default spin-then-wait barriers make each small
    # torch op wait for a descheduled thread: 2 threads measured ~500× slower per elementwise op
    # than 1 thread here. PASSIVE waiting removes that; it must be set before torch loads.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    import torch

    from methods.corefgs.rasterizer import enumerate_pairs, render, sim3_exp, transform_gaussians

    torch.set_num_threads(args.threads)
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, "
        f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY')}, median of {args.repeat}"
    )
    print("times in ms as wall / process CPU (CPU sums all threads)")
    print(
        f"{'Gaussians':>9} {'res':>8} {'pairs':>7} {'forward':>13} {'fwd+bwd':>13} {'Sim3 step':>13} "
        f"{'reused pairs':>13}"
    )
    for n in args.sizes:
        params = room_gaussians(n)
        for res in args.resolutions:
            w, h = (int(v) for v in res.lower().split("x"))
            cam = camera(w, h)

            def fwd():
                with torch.no_grad():
                    return render(*params, cam)

            leaves = [p.clone().requires_grad_() for p in params]

            def fwd_bwd():
                out = render(*leaves, cam)
                loss = out.features.abs().mean() + 0.2 * out.depth.abs().mean()
                loss.backward()

            omega = torch.zeros(3, requires_grad=True)
            trans = torch.zeros(3, requires_grad=True)
            log_s = torch.zeros((), requires_grad=True)

            def sim3_step(pairs=None):
                s, R, t = sim3_exp(omega, trans, log_s)
                m, q, ls = transform_gaussians(params[0], params[1], params[2], s, R, t)
                out = render(m, q, ls, params[3], params[4], cam, pairs=pairs)
                loss = out.features.abs().mean() + 0.2 * out.depth.abs().mean()
                loss.backward()

            pair_list = enumerate_pairs(*params[:4], cam)

            pairs = fwd().n_pairs
            cells = [median_ms(f, args.repeat) for f in (fwd, fwd_bwd, sim3_step, lambda: sim3_step(pair_list))]
            cells = " ".join(f"{w:>6.0f} /{c:>5.0f}" for w, c in cells)
            print(f"{n:>9} {res:>8} {pairs / 1e6:>6.2f}M {cells}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
