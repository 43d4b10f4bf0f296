"""A small deforming-tube example in the authors' (T, N, 6) XYZRGB export format.

It stands in for a 4DGS reconstruction until the synthetic phantom exists: a
beaded silicone tube (ICA-sized, 4 mm diameter) whose primitives come in clumps of
bead colour around each bead, plus grey wall primitives (removed by the colour
filter) and isolated floaters (DBSCAN noise). Motion is known in closed form:

- ``pull``: a localized lateral pull, Gaussian falloff around the tube's mid
  point, peak ``magnitude_mm`` at the last frame (linear ramp from frame 0);
- ``bulk``: rigid translation by ``magnitude_mm`` (the rigid-motion control).

Each primitive also carries small independent per-frame jitter (reconstruction
noise), so the spatial coherence filter has something to do.
"""

from __future__ import annotations

import numpy as np

CONDITIONS = ("pull", "bulk")


def _poisson_disk_on_tube(rng, n_trials, radius_mm, length_mm, spacing_mm):
    # Dart throwing on the unrolled cylinder (periodic in the angle).
    circumference = 2 * np.pi * radius_mm
    candidates = np.column_stack([
        rng.uniform(-length_mm / 2, length_mm / 2, n_trials),
        rng.uniform(0, circumference, n_trials),
    ])
    accepted: list[np.ndarray] = []
    for point in candidates:
        if accepted:
            arr = np.asarray(accepted)
            dx = arr[:, 0] - point[0]
            ds = np.abs(arr[:, 1] - point[1])
            ds = np.minimum(ds, circumference - ds)
            if np.min(dx * dx + ds * ds) < spacing_mm**2:
                continue
        accepted.append(point)
    uv = np.asarray(accepted)
    angle = uv[:, 1] / radius_mm
    return np.column_stack([uv[:, 0], radius_mm * np.cos(angle), radius_mm * np.sin(angle)])


def tube_displacement(rest_mm: np.ndarray, fraction: float, *, condition: str,
                      magnitude_mm: float, length_mm: float) -> np.ndarray:
    """Displacement (mm) of material points ``rest_mm`` (M, 3) at ramp ``fraction`` in [0, 1]."""
    if condition == "bulk":
        return np.broadcast_to(np.array([0.0, magnitude_mm, 0.0]) * fraction, rest_mm.shape).copy()
    if condition == "pull":
        width = length_mm / 6
        falloff = np.exp(-0.5 * (rest_mm[:, 0] / width) ** 2)
        out = np.zeros_like(rest_mm)
        out[:, 1] = magnitude_mm * fraction * falloff
        return out
    raise ValueError(f"unknown condition {condition!r}; expected one of {CONDITIONS}")


def make_tube_example(
    *,
    condition: str = "pull",
    magnitude_mm: float = 2.0,
    n_frames: int = 12,
    radius_mm: float = 2.0,
    length_mm: float = 36.0,
    bead_spacing_mm: float = 1.05,
    primitives_per_bead: int = 14,
    bead_spread_mm: float = 0.06,
    n_wall_primitives: int = 1500,
    n_floaters: int = 60,
    jitter_mm: float = 0.01,
    seed: int = 0,
) -> np.ndarray:
    """Generate the deforming-tube example.

    Parameters
    ----------
    condition : {"pull", "bulk"}
        Localized lateral pull or rigid translation.
    magnitude_mm : float
        Peak displacement at the last frame (mm).
    n_frames : int
        Number of frames T (>= 2); displacement ramps linearly from frame 0.
    radius_mm, length_mm : float
        Tube geometry (tube axis = x, centred on the origin).
    bead_spacing_mm : float
        Minimum distance between bead centres on the surface; must exceed the
        DBSCAN eps plus twice the bead spread so beads stay separate clusters.
    primitives_per_bead : int
        Gaussian primitives per bead.
    bead_spread_mm : float
        Standard deviation of primitive offsets around a bead centre (clipped at 2 sigma).
    n_wall_primitives, n_floaters : int
        Grey wall primitives and isolated floaters.
    jitter_mm : float
        Per-frame, per-primitive reconstruction noise (std, mm).
    seed : int
        Random seed; the output is a pure function of the arguments.

    Returns
    -------
    xyzrgb : ndarray of float32, shape (T, N, 6)
        Positions (mm) and RGB in [0, 1] per frame.
    """
    if condition not in CONDITIONS:
        raise ValueError(f"unknown condition {condition!r}; expected one of {CONDITIONS}")
    if n_frames < 2:
        raise ValueError("n_frames must be >= 2")
    rng = np.random.default_rng(seed)
    beads = _poisson_disk_on_tube(rng, 4000, radius_mm, length_mm, bead_spacing_mm)
    n_beads = len(beads)
    # Bead colours: fluorescent reds with per-bead variation in hue and brightness.
    hues = rng.choice(5, n_beads)
    palette = np.array([[0.95, 0.15, 0.12], [0.85, 0.30, 0.10], [0.90, 0.10, 0.35],
                        [0.70, 0.12, 0.10], [1.00, 0.45, 0.25]])
    bead_rgb = np.clip(palette[hues] + rng.normal(0, 0.02, (n_beads, 3)), 0, 1)

    offsets = np.clip(rng.normal(0, bead_spread_mm, (n_beads, primitives_per_bead, 3)),
                      -2 * bead_spread_mm, 2 * bead_spread_mm)
    bead_points = (beads[:, None, :] + offsets).reshape(-1, 3)
    bead_colors = np.repeat(bead_rgb, primitives_per_bead, axis=0)
    bead_colors = np.clip(bead_colors + rng.normal(0, 0.01, bead_colors.shape), 0, 1)

    angle = rng.uniform(0, 2 * np.pi, n_wall_primitives)
    wall_points = np.column_stack([rng.uniform(-length_mm / 2, length_mm / 2, n_wall_primitives),
                                   radius_mm * np.cos(angle), radius_mm * np.sin(angle)])
    grey = rng.uniform(0.15, 0.3, (n_wall_primitives, 1))
    wall_colors = np.clip(grey + rng.normal(0, 0.005, (n_wall_primitives, 3)), 0, 1)

    floaters = rng.uniform([-length_mm / 2, -3 * radius_mm, -3 * radius_mm],
                           [length_mm / 2, 3 * radius_mm, 3 * radius_mm], (n_floaters, 3))
    floater_colors = np.clip(palette[rng.choice(5, n_floaters)], 0, 1)

    rest = np.concatenate([bead_points, wall_points, floaters])
    colors = np.concatenate([bead_colors, wall_colors, floater_colors])
    fractions = np.linspace(0.0, 1.0, n_frames)
    out = np.empty((n_frames, len(rest), 6), dtype=np.float32)
    for t, fraction in enumerate(fractions):
        moved = rest + tube_displacement(rest, fraction, condition=condition,
                                         magnitude_mm=magnitude_mm, length_mm=length_mm)
        if t:
            moved = moved + rng.normal(0, jitter_mm, moved.shape)
        out[t, :, :3] = moved
        out[t, :, 3:] = colors
    return out
