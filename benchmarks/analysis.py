"""Paper-scale timing of the analysis chain against an I/O floor.

Builds a synthetic, paper-scale input in memory (default: 70,000 Gaussian
primitives, 200 frames, ~2,500 bead clusters on three vessel-like tubes), runs the
analysis chain through the public API only, timing each stage with
``time.perf_counter``:

    filter_primitives -> cluster_primitives -> track_clusters -> delaunay_edges
    -> spatial_coherence_filter -> edge_stretch -> neo_hookean_stress
    -> 5 x (sphere_roi, roi_displacement, roi_stress, max_median)

and compares the end-to-end chain time with a floor measured in the same
process: loading the same (T, N, 3) float32 positions from a ``.npy`` file and
touching every value once (best of 3).

Run::

    python benchmarks/analysis.py --primitives 70000 --frames 200 --clusters 2500

The last line printed is ``ratio_to_floor: X`` (end-to-end chain seconds divided
by floor seconds).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

from vessel4d import graph, metrics

# Geometry of the synthetic vessel (mm).
TUBE_RADIUS_MM = 1.75
N_AROUND = 9                 # beads per ring: chord 2 R sin(pi / 9) = 1.20 mm
RING_SPACING_MM = 1.2        # axial spacing of the rings
TUBE_GAP_MM = 8.0            # distance between tube axes (4.5 mm wall to wall)
N_TUBES = 3
BEAD_SPREAD_MM = 0.05        # 1-sigma spread of a bead's primitives ...
BEAD_CLIP_MM = 0.12          # ... clipped per axis (max offset 0.21 mm)
BEAD_HUES = np.array([       # reddish bead colours (RGB)
    [0.85, 0.15, 0.10],
    [0.70, 0.05, 0.25],
    [0.95, 0.40, 0.20],
    [0.55, 0.05, 0.05],
    [0.90, 0.25, 0.45],
])
COLOR_NOISE = 0.01
EPS_MM = 0.7                 # DBSCAN eps (paper)
ROI_RADIUS_MM = 5.0


def build_input(n_primitives: int, n_frames: int, n_clusters: int, seed: int) -> dict:
    """Synthetic primitives on three tubes with a localized, ramped pull."""
    rng = np.random.default_rng(seed)
    per_bead = 25
    n_bead_prims = n_clusters * per_bead
    if n_bead_prims > n_primitives:
        per_bead = max(3, n_primitives // n_clusters)
        n_bead_prims = n_clusters * per_bead
    n_extra = n_primitives - n_bead_prims

    # Bead centres: staggered rings on N_TUBES parallel tubes along x.
    per_tube = -(-n_clusters // N_TUBES)
    n_rings = -(-per_tube // N_AROUND)
    ring = np.repeat(np.arange(n_rings), N_AROUND)
    slot = np.tile(np.arange(N_AROUND), n_rings)
    theta = 2 * np.pi * (slot + 0.5 * (ring % 2)) / N_AROUND
    x = ring * RING_SPACING_MM
    tube_centres = []
    for tube in range(N_TUBES):
        c = np.stack([x, TUBE_RADIUS_MM * np.cos(theta) + tube * TUBE_GAP_MM,
                      TUBE_RADIUS_MM * np.sin(theta)], axis=1)
        tube_centres.append(c[:per_tube])
    centres = np.concatenate(tube_centres)[:n_clusters]
    centres += rng.normal(0.0, 0.01, centres.shape)  # break exact symmetry (Delaunay)
    min_sep = _min_separation(centres)

    # Bead primitives.
    offsets = np.clip(rng.normal(0.0, BEAD_SPREAD_MM, (n_bead_prims, 3)),
                      -BEAD_CLIP_MM, BEAD_CLIP_MM)
    bead_of = np.repeat(np.arange(n_clusters), per_bead)
    bead_pos = centres[bead_of] + offsets
    hue_of_bead = rng.integers(0, len(BEAD_HUES), n_clusters)
    bead_col = np.clip(BEAD_HUES[hue_of_bead[bead_of]]
                       + rng.normal(0.0, COLOR_NOISE, (n_bead_prims, 3)), 0, 1)
    bead_scale = rng.uniform(0.08, 0.25, (n_bead_prims, 3))
    bead_opacity = rng.uniform(0.3, 1.0, n_bead_prims)

    # Extra primitives on the surface: grey, faint or tiny (all filtered out),
    # plus a few isolated coloured ones inside the lumen (DBSCAN noise).
    kind = rng.integers(0, 3, n_extra)
    n_stray = min(n_extra // 50, 200)
    kind[:n_stray] = 3
    anchor = centres[rng.integers(0, n_clusters, n_extra)]
    extra_pos = anchor + rng.normal(0.0, 0.3, (n_extra, 3))
    extra_col = np.clip(BEAD_HUES[rng.integers(0, len(BEAD_HUES), n_extra)]
                        + rng.normal(0.0, COLOR_NOISE, (n_extra, 3)), 0, 1)
    grey = rng.uniform(0.3, 0.8, n_extra)[:, None] + rng.normal(0.0, 0.005, (n_extra, 3))
    extra_col[kind == 0] = np.clip(grey[kind == 0], 0, 1)
    extra_scale = rng.uniform(0.08, 0.25, (n_extra, 3))
    extra_scale[kind == 2] = rng.uniform(0.01, 0.06, ((kind == 2).sum(), 3))
    extra_opacity = rng.uniform(0.3, 1.0, n_extra)
    extra_opacity[kind == 1] = rng.uniform(0.0, 0.04, (kind == 1).sum())
    stray = np.flatnonzero(kind == 3)
    # Strays on the tube axes, spaced well over eps apart (tube_len / 67 = 1.7 mm).
    tube_len = n_rings * RING_SPACING_MM
    per_axis = max(1, -(-len(stray) // N_TUBES))
    extra_pos[stray] = np.stack([
        (np.arange(len(stray)) // N_TUBES + 0.5) * (tube_len / per_axis),
        (np.arange(len(stray)) % N_TUBES) * TUBE_GAP_MM,
        np.zeros(len(stray))], axis=1)

    # Interleave beads and extras so the primitive order is not bead-sorted.
    pos0 = np.concatenate([bead_pos, extra_pos])
    colors = np.concatenate([bead_col, extra_col])
    scales = np.concatenate([bead_scale, extra_scale])
    opacity = np.concatenate([bead_opacity, extra_opacity])
    order = rng.permutation(n_primitives)
    pos0, colors, scales, opacity = pos0[order], colors[order], scales[order], opacity[order]

    # Deformation: Gaussian-localized pull (device traction) ramped up and back
    # over the sequence, plus a slow global breathing, plus per-frame noise.
    t = np.linspace(0.0, 1.0, n_frames)
    ramp = np.sin(np.pi * t) ** 2
    pull_centre = np.array([0.5 * tube_len, TUBE_GAP_MM, 0.0])
    weight = np.exp(-np.sum((pos0 - pull_centre) ** 2, axis=1) / (2 * 10.0**2))
    pull = (weight[:, None] * np.array([1.5, 0.0, 0.4])).astype(np.float32)
    breathe = 0.02 * np.sin(2 * np.pi * 3 * t)  # radial, about each tube axis
    positions = np.empty((n_frames, n_primitives, 3), dtype=np.float32)
    pos0_32 = pos0.astype(np.float32)
    axis = np.zeros_like(pos0)
    axis[:, 1] = np.clip(np.round(pos0[:, 1] / TUBE_GAP_MM), 0, N_TUBES - 1) * TUBE_GAP_MM
    radial = (pos0 - axis) * np.array([0.0, 1.0, 1.0])
    radial = radial.astype(np.float32)
    for f in range(n_frames):
        frame = pos0_32 + np.float32(breathe[f]) * radial + np.float32(ramp[f]) * pull
        if f:
            frame += rng.standard_normal((n_primitives, 3), dtype=np.float32) * np.float32(0.005)
        positions[f] = frame
    return {
        "positions": positions, "colors": colors, "scales": scales, "opacity": opacity,
        "centres": centres, "pull_centre": pull_centre, "min_bead_separation_mm": min_sep,
        "max_bead_offset_mm": float(np.sqrt(3) * BEAD_CLIP_MM),
    }


def _min_separation(points: np.ndarray) -> float:
    from scipy.spatial import cKDTree

    d, _ = cKDTree(points).query(points, k=2)
    return float(d[:, 1].min())


def run_chain(data: dict, timings: dict | None = None) -> dict:
    """The analysis chain through the public API; per-stage times into ``timings``."""
    clock = time.perf_counter

    def timed(name, fn, *args, **kwargs):
        start = clock()
        result = fn(*args, **kwargs)
        if timings is not None:
            timings[name] = min(timings.get(name, np.inf), clock() - start)
        return result

    positions = data["positions"]
    n_frames, n_points, _ = positions.shape
    keep = timed("filter_primitives", graph.filter_primitives,
                 data["scales"], data["opacity"], data["colors"])
    kept = np.flatnonzero(keep)
    kept_labels = timed("cluster_primitives", graph.cluster_primitives,
                        positions[0, kept], data["colors"][kept])
    labels = np.full(n_points, -1, dtype=np.int64)
    labels[kept] = kept_labels
    valid = np.ones((n_frames, n_points), dtype=bool)
    vertices, present = timed("track_clusters", graph.track_clusters,
                              positions, labels, valid=valid)
    edges = timed("delaunay_edges", graph.delaunay_edges, vertices[0])
    filtered = timed("spatial_coherence_filter", graph.spatial_coherence_filter,
                     vertices, edges, present=present)
    stretch = timed("edge_stretch", metrics.edge_stretch, filtered, edges)
    stress = timed("neo_hookean_stress", metrics.neo_hookean_stress, stretch)

    # Five 5 mm spheres: at the pull and at four beads spread along the tubes.
    centres = data["centres"]
    picks = [data["pull_centre"]] + [centres[i] for i in
                                     np.linspace(0, len(centres) - 1, 4).astype(int)]

    def rois():
        rest = filtered[0]
        out = []
        for centre in picks:
            roi = metrics.sphere_roi(rest, centre, ROI_RADIUS_MM)
            d = metrics.roi_displacement(filtered, roi)
            s = metrics.roi_stress(stress, edges, roi)
            out.append((roi.size, metrics.max_median(d), metrics.max_median(s)))
        return out

    roi_summary = timed("rois (5 x sphere/disp/stress/max)", rois)
    return {"labels": labels, "n_clusters": int(labels.max()) + 1, "edges": edges,
            "present": present, "roi_summary": roi_summary}


def floor_seconds(positions: np.ndarray, repeat: int = 3) -> float:
    """Best-of-``repeat`` time to np.load the positions .npy and touch every value."""
    fd, path = tempfile.mkstemp(suffix=".npy")
    os.close(fd)
    try:
        np.save(path, positions)
        best = np.inf
        for _ in range(repeat):
            start = time.perf_counter()
            loaded = np.load(path)
            loaded.sum()
            best = min(best, time.perf_counter() - start)
            del loaded
        return best
    finally:
        os.unlink(path)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--primitives", type=int, default=70_000)
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--clusters", type=int, default=2_500)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=3,
                        help="runs of the per-stage and end-to-end timings (best kept)")
    args = parser.parse_args(argv)

    t0 = time.perf_counter()
    data = build_input(args.primitives, args.frames, args.clusters, args.seed)
    pos = data["positions"]
    print(f"input: {pos.shape[1]} primitives x {pos.shape[0]} frames "
          f"({pos.dtype}, {pos.nbytes / 2**20:.1f} MiB), {args.clusters} intended clusters; "
          f"min bead separation {data['min_bead_separation_mm']:.3f} mm, "
          f"max bead offset {data['max_bead_offset_mm']:.3f} mm, eps {EPS_MM} mm; "
          f"built in {time.perf_counter() - t0:.2f} s")

    # One untimed run first (imports, thread pools, first-touch of allocations), as
    # the floor is also timed warm (best of 3).
    result = run_chain(data)
    timings: dict[str, float] = {}
    for _ in range(max(1, args.repeat)):
        run_chain(data, timings)
    n_found = result["n_clusters"]
    n_noise = int(((result["labels"] < 0)).sum())
    print(f"clusters found: {n_found} (intended {args.clusters}, "
          f"{100 * (n_found - args.clusters) / args.clusters:+.2f}%); "
          f"{n_noise} primitives filtered or noise; {len(result['edges'])} edges")
    if abs(n_found - args.clusters) > 0.02 * args.clusters:
        print(f"WARNING: cluster count {n_found} is not near the intended {args.clusters}",
              file=sys.stderr)
    for size, (d, fd), (s, fs) in result["roi_summary"]:
        print(f"  ROI {size:4d} vertices: max median displacement {d:.3f} mm @ frame {fd}, "
              f"max median |stress| {s:.4f} MPa @ frame {fs}")

    end_to_end = np.inf
    for _ in range(max(1, args.repeat)):
        start = time.perf_counter()
        run_chain(data)
        end_to_end = min(end_to_end, time.perf_counter() - start)
    floor = floor_seconds(pos)

    width = max(len(k) for k in timings)
    print("stage timings (s, best of %d):" % max(1, args.repeat))
    for name, seconds in timings.items():
        print(f"  {name:<{width}}  {seconds:8.4f}")
    stage_sum = sum(timings.values())
    print(f"  {'sum of stages':<{width}}  {stage_sum:8.4f}")
    print(f"total (end-to-end chain): {end_to_end:.4f} s")
    print(f"floor (np.load {pos.nbytes / 2**20:.1f} MiB .npy + sum, best of 3): {floor:.4f} s")
    print(f"ratio_to_floor: {end_to_end / floor:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
