"""Fit the ``pull`` condition's lattice to the paper's ground-truth regional response.

The paper's Blender lattice is not published, only what it did to the five ROIs
(Table S2: max-median displacement per mm of pull and stress proxy at each pull). Our
phantom has its own geometry, so the control displacements of our lattice
(:class:`vessel4d.synthetic.deform.PlanarLattice`) are fitted to that response once,
by this module, and shipped as the module :mod:`vessel4d.synthetic.regional_pull_lattice`
(a module, not a data file, so that the code digests behind Snakemake's rerun triggers
cover it); the workflow only reads it. Refit (a few minutes on one CPU core, needs
torch)::

    python -m vessel4d.synthetic.pull_fit

The objective (all terms dimensionless), for the field ``U`` (mm per mm of pull):

- ``displacement_weight * sum_r log(d_r / d_r*)^2``, ``d_r`` the median ``|U|`` over
  ROI r's mesh vertices and ``d_r*`` Table S2's 1 mm GT column;
- ``sum_r log(s_r / s_r*)^2``, ``s_r`` the max over the ramp of the median edge stress
  proxy in ROI r at the reference pull (5 mm) and ``s_r*`` Table S2's 5 mm GT column;
- ``smoothness^2 * sum |second differences of the control grid|^2`` (mm^2);
- ``anchor_weight * sum |U|^2`` at the vessel ends (ICA inlet, M2 outlets), which
  the tubing of a benchtop rig holds in place;
- ``strain_weight * 1e3 * mean_e relu(|sigma_e| - stress_allowance_mpa)^2`` over every
  mesh edge at the reference pull: keeps strain small away from the ROIs too (the
  paper's pull carries the M1/M2 region along with small strain; the fit must not buy
  the ROI values with a hot spot between them).

Adam (cosine-annealed step) from a uniform translation along the pull direction;
torch float64 on one thread.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from vessel4d import metrics
from vessel4d.io.artifact import atomic_path
from vessel4d.synthetic.deform import PlanarLattice, cubic_bspline
from vessel4d.synthetic.phantom import Phantom, build_phantom, roi_definitions
from vessel4d.validation import paper

REFERENCE_PULL_MM = 5.0


def _grid(phantom: Phantom, spacing_mm: float) -> tuple[np.ndarray, tuple[int, int]]:
    """Node (0, 0) and grid shape of a lattice whose bases cover the phantom with margin."""
    v = np.asarray(phantom.vertices)
    # Two node spacings of margin: every vertex sees its full 4 x 4 window of nodes.
    lo = np.floor(v.min(0)[:2] - 2 * spacing_mm)
    shape = tuple(int(n) + 1 for n in np.ceil((v.max(0)[:2] + 2 * spacing_mm - lo) / spacing_mm))
    return lo, shape


def _dense_basis(points_mm: np.ndarray, origin_mm: np.ndarray, spacing_mm: float,
                 shape: tuple[int, int]) -> np.ndarray:
    """Basis weights, shape (M, nx * ny), of every node at ``points_mm`` (M, 3)."""
    gx = origin_mm[0] + spacing_mm * np.arange(shape[0])
    gy = origin_mm[1] + spacing_mm * np.arange(shape[1])
    bx = cubic_bspline((points_mm[:, 0:1] - gx[None]) / spacing_mm)
    by = cubic_bspline((points_mm[:, 1:2] - gy[None]) / spacing_mm)
    return (bx[:, :, None] * by[:, None, :]).reshape(len(points_mm), -1)


def vessel_ends(phantom: Phantom) -> np.ndarray:
    """ICA inlet and the two M2 outlets (mm), shape (3, 3): held by the rig's tubing."""
    c = phantom.centerlines
    return np.array([c["ica"][0], c["m2_superior"][-1], c["m2_inferior"][-1]])


def fit_regional_pull(phantom: Phantom | None = None, *, spacing_mm: float = 8.0,
                      displacement_weight: float = 9.0, smoothness: float = 0.1,
                      anchor_weight: float = 4.0, strain_weight: float = 1.0,
                      stress_allowance_mpa: float = 0.1, iterations: int = 5000,
                      learning_rate: float = 0.05, roi_radius_mm: float = 3.0,
                      progress: bool = True) -> PlanarLattice:
    """Fit the in-plane control displacements of the regional-pull lattice.

    Parameters
    ----------
    phantom : Phantom, optional
        Default ``build_phantom()``.
    spacing_mm : float, keyword-only
        Lattice node spacing (mm); a node's basis reaches ``2 * spacing_mm``.
    displacement_weight, smoothness, anchor_weight, strain_weight : float, keyword-only
        Objective weights (module docstring).
    stress_allowance_mpa : float, keyword-only
        Edge stress proxy (MPa) at the 5 mm pull below which the strain term is zero.
    iterations : int, keyword-only
        Adam steps.
    learning_rate : float, keyword-only
        Adam step size (mm per mm of pull).
    roi_radius_mm : float, keyword-only
        ROI sphere radius (mm), as in the workflow.

    Returns
    -------
    lattice : PlanarLattice
        Control displacements per mm of pull (``magnitude_mm = 1``), z components 0.
    """
    import torch  # the fit is a development tool; the workflow only reads its result
    from tqdm import tqdm

    phantom = build_phantom() if phantom is None else phantom
    torch.set_num_threads(1)
    v = np.asarray(phantom.vertices, dtype=np.float64)
    e = np.asarray(phantom.edges)
    origin, shape = _grid(phantom, spacing_mm)
    basis = torch.tensor(_dense_basis(v, origin, spacing_mm, shape))
    ends = torch.tensor(_dense_basis(vessel_ends(phantom), origin, spacing_mm, shape))
    rois = roi_definitions(phantom, radius_mm=roi_radius_mm)
    members = [metrics.sphere_roi(v, r["center_mm"], r["radius_mm"]) for r in rois]
    roi_edges = [np.flatnonzero(np.isin(e[:, 0], m) & np.isin(e[:, 1], m)) for m in members]
    members = [torch.tensor(m) for m in members]
    roi_edge_index = torch.tensor(np.concatenate(roi_edges))
    roi_split = torch.tensor(np.cumsum([len(x) for x in roi_edges])[:-1])
    target_d = torch.tensor(paper.gt_displacement_per_mm())
    target_s = torch.tensor(paper.gt_stress_at(REFERENCE_PULL_MM))
    x0 = torch.tensor(v)
    ea, eb = torch.tensor(e[:, 0]), torch.tensor(e[:, 1])
    rest = (x0[ea] - x0[eb]).norm(dim=1)
    # The workflow's Neo-Hookean mapping (metrics.neo_hookean_stress), in torch for autograd.
    mu = metrics.shear_modulus(metrics.StressSettings.youngs_modulus_mpa,
                               metrics.StressSettings.poisson_ratio)

    def edge_stress(u, pull_mm):
        x = x0 + pull_mm * u
        lam = (x[ea] - x[eb]).norm(dim=1) / rest
        return (mu * (lam**2 - 1.0 / lam)).abs()

    start = np.tile(np.asarray(phantom.landmarks["pull_direction"])[:2] * 0.9, (basis.shape[1], 1))
    control = torch.tensor(start, requires_grad=True)
    optimizer = torch.optim.Adam([control], lr=learning_rate)
    # A constant step leaves Adam rattling around the minimum; anneal it to settle.
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=int(iterations),
                                                          eta_min=learning_rate / 100)
    for _ in tqdm(range(int(iterations)), desc="fit regional pull", disable=not progress):
        optimizer.zero_grad()
        u = torch.cat([basis @ control, torch.zeros(len(v), 1, dtype=torch.float64)], 1)
        d = torch.stack([u[m].norm(dim=1).median() for m in members])
        s = torch.stack([
            torch.stack([part.median() for part in torch.tensor_split(
                edge_stress(u, f * REFERENCE_PULL_MM)[roi_edge_index], roi_split)])
            for f in (0.5, 1.0)]).max(0).values
        g = control.reshape(*shape, 2)
        rough = (((g[2:] - 2 * g[1:-1] + g[:-2]) ** 2).sum()
                 + ((g[:, 2:] - 2 * g[:, 1:-1] + g[:, :-2]) ** 2).sum()
                 + 2 * ((g[1:, 1:] - g[1:, :-1] - g[:-1, 1:] + g[:-1, :-1]) ** 2).sum())
        hot = torch.relu(edge_stress(u, REFERENCE_PULL_MM) - stress_allowance_mpa)
        loss = (displacement_weight * ((d / target_d).log() ** 2).sum()
                + ((s.clamp_min(1e-9) / target_s).log() ** 2).sum()
                + smoothness**2 * rough + anchor_weight * ((ends @ control) ** 2).sum()
                + strain_weight * 1e3 * (hot**2).mean())
        loss.backward()
        optimizer.step()
        schedule.step()
    fitted = control.detach().numpy().reshape(*shape, 2)
    full = np.concatenate([fitted, np.zeros((*shape, 1))], axis=2)
    return PlanarLattice(origin, spacing_mm, np.round(full, 5), 1.0)


LATTICE_MODULE = Path(__file__).with_name("regional_pull_lattice.py")


def lattice_module_text(lattice: PlanarLattice, *, command: str) -> str:
    """Source of the ``regional_pull_lattice`` module holding ``lattice`` (one node a line)."""
    doc = lattice.to_dict()
    head = {k: v for k, v in doc.items() if k != "control_mm"}
    lines = ['"""The fitted control lattice of the ``pull`` condition (generated, do not edit).',
             "", f"Written by ``{command}``", "(:mod:`vessel4d.synthetic.pull_fit`); read by",
             ":func:`vessel4d.synthetic.deform.regional_pull`. ``control_mm[i][j]`` is the",
             "displacement (mm per mm of pull) of node (i, j), at x = origin + i * spacing,",
             'y = origin + j * spacing.', '"""', "", "LATTICE = {"]
    lines += [f"    {json.dumps(k)}: {json.dumps(v)}," for k, v in head.items()]
    lines.append('    "control_mm": [')
    for i, row in enumerate(doc["control_mm"]):
        lines.append("        [")
        lines += [f"            {json.dumps(node)},  # ({i}, {j})" for j, node in enumerate(row)]
        lines.append("        ],")
    lines += ["    ],", "}", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=LATTICE_MODULE)
    parser.add_argument("--iterations", type=int, default=5000)
    parser.add_argument("--spacing-mm", type=float, default=8.0)
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    lattice = fit_regional_pull(iterations=args.iterations, spacing_mm=args.spacing_mm)
    command = (f"python -m vessel4d.synthetic.pull_fit --iterations {args.iterations} "
               f"--spacing-mm {args.spacing_mm:g}")
    with atomic_path(args.out) as tmp:
        tmp.write_text(lattice_module_text(lattice, command=command))
    print(f"wrote {args.out} in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
