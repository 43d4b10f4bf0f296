"""Forward+backward timing of the pure-PyTorch Gaussian rasterizer against a pair floor.

For each Gaussian count (5k / 20k / 50k) and square view size (160 / 320 px), builds
random Gaussians on the surface of a vessel-like tube (an arc of radius 20 mm with a
1.75 mm lumen radius, 60 mm long, in the board plane) seen by camera 2 of the
paper's rig (``vessel4d.synthetic.cameras.paper_rig``) with the 1200 px crop's focal
length of 3200 px scaled to the view size, and times one ``rasterize`` call plus
``backward()`` of an L1 loss through the public API (median of ``--repeat`` runs after
one warm-up).

Floor, in the same process and for the same number of composited pairs P: the least
per-pair work any pair-list rasterizer does, i.e. one gather of 10 per-Gaussian
features per pair, one ``exp`` per pair and one scatter-add of a weighted RGB per pair
into the image, forward only (best of 5). ``ratio_to_floor`` = forward+backward time /
floor.

Run::

    python benchmarks/render.py            # 5k/20k/50k x 160/320 px, 5 repeats
    python benchmarks/render.py --quick    # 5k/20k x 160 px, 3 repeats
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import torch

from vessel4d.reconstruct.raster import RasterCamera, rasterize
from vessel4d.synthetic.cameras import PAPER_CAMERA_CENTERS_MM, look_at

TUBE_RADIUS_MM = 1.75
ARC_RADIUS_MM = 20.0
ARC_LENGTH_MM = 60.0
CROP_PX, CROP_FOCAL_PX = 1200, 3200.0   # paper: 1200 px crops of the f = 3200 px views
CAMERA = 2


def build_scene(n: int, seed: int) -> dict[str, torch.Tensor]:
    """``n`` Gaussians on the tube surface, sized like a fitted model (~ their spacing)."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(0, ARC_LENGTH_MM, n)
    phi = s / ARC_RADIUS_MM - 0.5 * ARC_LENGTH_MM / ARC_RADIUS_MM
    theta = rng.uniform(0, 2 * np.pi, n)
    centre = np.column_stack([ARC_RADIUS_MM * np.cos(phi) - ARC_RADIUS_MM, ARC_RADIUS_MM * np.sin(phi),
                              np.zeros(n)])
    radial = np.column_stack([np.cos(phi), np.sin(phi), np.zeros(n)])
    normal = np.cos(theta)[:, None] * radial + np.sin(theta)[:, None] * np.array([0.0, 0.0, 1.0])
    means = centre + TUBE_RADIUS_MM * normal
    spacing = np.sqrt(2 * np.pi * TUBE_RADIUS_MM * ARC_LENGTH_MM / n)
    scales = spacing * rng.uniform(0.3, 1.0, (n, 3))
    scene = {"means": means, "quats": rng.normal(size=(n, 4)), "scales": scales,
             "opacities": rng.uniform(0.3, 0.95, n), "colors": rng.uniform(0.2, 0.9, (n, 3))}
    return {k: torch.tensor(v, dtype=torch.float32, requires_grad=True) for k, v in scene.items()}


def make_camera(px: int) -> RasterCamera:
    R, t = look_at(np.array(PAPER_CAMERA_CENTERS_MM[CAMERA]))
    f = CROP_FOCAL_PX * px / CROP_PX
    c = (px - 1) / 2.0
    return RasterCamera(K=[[f, 0, c], [0, f, c], [0, 0, 1]], R_cam_world=R, t_cam_world=t,
                        width=px, height=px)


def _args(scene):
    return [scene[k] for k in ("means", "quats", "scales", "opacities", "colors")]


def time_view(scene, camera, target, repeat: int, backend: str = "torch") -> dict:
    """Median forward and forward+backward seconds, pairs, saved autograd bytes (torch
    tensors only: the numba backend keeps its per-pair state as numpy arrays)."""
    def once():
        for x in _args(scene):
            x.grad = None
        start = time.perf_counter()
        out = rasterize(*_args(scene), camera, backend=backend)
        mid = time.perf_counter()
        (out.image - target).abs().mean().backward()
        return mid - start, time.perf_counter() - start, out

    once()  # warm-up: allocator, thread pool
    fwd, total = [], []
    for _ in range(repeat):
        f, t, out = once()
        fwd.append(f)
        total.append(t)
    saved = {}

    def pack(x):
        saved[(x.data_ptr(), x.dtype, tuple(x.shape))] = x.numel() * x.element_size()
        return x

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda x: x):
        rasterize(*_args(scene), camera, backend=backend)
    return {"fwd": float(np.median(fwd)), "total": float(np.median(total)), "min_total": min(total),
            "pairs": out.n_pairs, "visible": int((out.radii > 0).sum()), "saved_bytes": sum(saved.values())}


def floor_seconds(n_gaussians: int, n_pairs: int, n_pixels: int, seed: int = 0) -> float:
    """Best of 5: gather 10 features per pair, one exp, scatter-add RGB into the image."""
    g = torch.Generator().manual_seed(seed)
    features = torch.rand(10, n_gaussians, generator=g)
    gid = torch.sort(torch.randint(0, n_gaussians, (n_pairs,), generator=g)).values
    pix = torch.randint(0, n_pixels, (n_pairs,), generator=g)
    best = np.inf
    for _ in range(5):
        start = time.perf_counter()
        f = features.index_select(1, gid)
        w = torch.exp(-f[0])
        torch.zeros(n_pixels, 3).index_add_(0, pix, (w[None] * f[1:4]).T)
        best = min(best, time.perf_counter() - start)
    return best


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--gaussians", type=int, nargs="+", default=[5_000, 20_000, 50_000])
    parser.add_argument("--px", type=int, nargs="+", default=[160, 320])
    parser.add_argument("--repeat", type=int, default=5, help="timed runs per case (median kept)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="5k/20k Gaussians at 160 px, 3 repeats")
    parser.add_argument("--backends", nargs="+", default=["torch", "numba"],
                        help="CPU backends to time; the first is the baseline of 'speedup'")
    args = parser.parse_args(argv)
    if args.quick:
        args.gaussians, args.px, args.repeat = [5_000, 20_000], [160], 3
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; camera {CAMERA} of the paper "
          f"rig, f = {CROP_FOCAL_PX:.0f} px x size/{CROP_PX}; median of {args.repeat} runs")
    header = (f"{'backend':>7} {'gaussians':>9} {'px':>4} {'visible':>7} {'pairs/view':>10} "
              f"{'fwd ms':>8} {'fwd+bwd ms':>10} {'(min)':>7} {'ms/Mpair':>8} {'saved MiB':>9} "
              f"{'floor ms':>8} {'ratio':>6} {'speedup':>7}")
    print(header)
    print("-" * len(header))
    worst = {backend: 0.0 for backend in args.backends}
    speedups = []
    for px in args.px:
        camera = make_camera(px)
        target = torch.full((px, px, 3), 0.5)
        for n in args.gaussians:
            scene = build_scene(n, args.seed)
            baseline = None
            for backend in args.backends:
                r = time_view(scene, camera, target, args.repeat, backend)
                floor = floor_seconds(n, max(r["pairs"], 1), px * px, args.seed)
                ratio = r["total"] / floor
                worst[backend] = max(worst[backend], ratio)
                baseline = baseline or r["total"]
                speedups.append(baseline / r["total"]) if backend != args.backends[0] else None
                saved = f"{r['saved_bytes'] / 2**20:>9.1f}" if backend == "torch" else f"{'-':>9}"
                print(f"{backend:>7} {n:>9} {px:>4} {r['visible']:>7} {r['pairs']:>10} "
                      f"{1e3 * r['fwd']:>8.1f} {1e3 * r['total']:>10.1f} "
                      f"{1e3 * r['min_total']:>7.1f} {1e3 * r['total'] / (r['pairs'] / 1e6):>8.1f} "
                      f"{saved} {1e3 * floor:>8.2f} {ratio:>6.1f} {baseline / r['total']:>7.2f}")
    for backend, value in worst.items():
        print(f"ratio_to_floor[{backend}]: {value:.2f} (worst case; fwd+bwd median / pair floor)")
    if speedups:
        print(f"speedup_vs_{args.backends[0]}: {min(speedups):.2f} (smallest, fwd+bwd medians)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
