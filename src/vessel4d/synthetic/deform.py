"""Known motion of the synthetic phantom: rigid translation and lattice (FFD) pulls.

Every deformation is a displacement field ``u(X, f)`` over REST (material)
coordinates ``X`` (mm), linear in the ramp fraction ``f``: frame ``t`` of ``T`` has
``f_t = t / (T - 1)``, so frame 0 is undeformed and the full displacement is reached
at the last frame.

Conditions (``make_deformation``):

- ``bulk``: rigid translation along +x (the zero-stress control; default 14 mm);
- ``pull``: the regional pull of the paper's synthetic sweep (stent retriever at the
  M1/M2 bifurcation pulled back along M1 towards the ICA; default 3 mm): a planar
  lattice (:class:`PlanarLattice`) whose control displacements are fitted to the
  paper's ground-truth regional response (Table S2: the M1/M2 region carried along
  with small strain, R3 moving a third of R2) and shipped in
  :mod:`vessel4d.synthetic.regional_pull_lattice` (:mod:`vessel4d.synthetic.pull_fit`
  writes it; a module rather than a data file so that the code digests of
  :mod:`vessel4d.provenance`, and with them Snakemake's rerun triggers and cache, see it);
- ``bench-cervical``: a single-node lattice pull at the bifurcation (:class:`LatticePull`)
  with a broad 40 mm lattice and a larger default
  (4 mm), standing in for the aspiration catheter placed in the cervical ICA (the
  vessel is unsupported over a long length, so a large region moves);
- ``bench-terminus``: the single-node pull with a 14 mm lattice and a smaller default
  (1.5 mm), standing in for the catheter at the ICA terminus (the vessel is supported
  up to the terminus, so the motion stays local).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Protocol, runtime_checkable

import numpy as np

from vessel4d.synthetic.phantom import Phantom, build_phantom

CONDITIONS = ("bulk", "pull", "bench-cervical", "bench-terminus")
DEFAULT_MAGNITUDE_MM = {"bulk": 14.0, "pull": 3.0, "bench-cervical": 4.0, "bench-terminus": 1.5}


def default_variant(condition: str) -> str:
    """Rendered variant of a condition when none is given: benchtop clutter for bench-*."""
    return "benchtop" if str(condition).startswith("bench") else "clean"
LATTICE_SIZE_MM = {"bench-cervical": 40.0, "bench-terminus": 14.0}


@runtime_checkable
class Deformation(Protocol):
    """A displacement field over rest coordinates, linear in the ramp fraction."""

    def displacement(self, points_mm: np.ndarray, fraction: float) -> np.ndarray:
        """Displacement (mm), shape (M, 3), of rest points ``points_mm`` (M, 3) at ``fraction``."""
        ...


def _as_points(points_mm) -> np.ndarray:
    p = np.asarray(points_mm, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points_mm must have shape (M, 3), got {p.shape}")
    return p


def _check_fraction(fraction: float) -> float:
    f = float(fraction)
    if not 0.0 <= f <= 1.0:
        raise ValueError(f"fraction must be in [0, 1], got {fraction}")
    return f


@dataclass(frozen=True, eq=False)
class BulkTranslation:
    """Rigid translation ``u = fraction * vector_mm`` (every point alike).

    Attributes
    ----------
    vector_mm : ndarray, shape (3,)
        Full translation (mm) at ``fraction = 1``.
    """

    vector_mm: np.ndarray

    def __post_init__(self):
        v = np.asarray(self.vector_mm, dtype=np.float64).reshape(3)
        v.setflags(write=False)
        object.__setattr__(self, "vector_mm", v)

    def displacement(self, points_mm: np.ndarray, fraction: float) -> np.ndarray:
        """Displacement (mm) of rest points.

        Parameters
        ----------
        points_mm : ndarray, shape (M, 3)
            Rest (material) positions (mm).
        fraction : float
            Ramp fraction in [0, 1].

        Returns
        -------
        u : ndarray of float64, shape (M, 3)
            ``fraction * vector_mm`` for every point (mm).
        """
        p = _as_points(points_mm)
        f = _check_fraction(fraction)
        return np.broadcast_to(f * self.vector_mm, p.shape).copy()


def cubic_bspline(s: np.ndarray) -> np.ndarray:
    """Centred uniform cubic B-spline basis ``B(s)`` (unit knot spacing).

    ``B(s) = 2/3 - s^2 + |s|^3 / 2`` for ``|s| < 1``, ``(2 - |s|)^3 / 6`` for
    ``1 <= |s| < 2`` and exactly 0 for ``|s| >= 2``; C2 everywhere, ``B(0) = 2/3``.

    Parameters
    ----------
    s : ndarray
        Coordinate in units of the knot spacing (dimensionless).

    Returns
    -------
    b : ndarray of float64, same shape as ``s``
    """
    a = np.abs(np.asarray(s, dtype=np.float64))
    # One branch-free expression, B = ((2 - a)_+^3 - 4 (1 - a)_+^3) / 6, equal to the
    # piecewise form above and cheaper than evaluating and selecting both pieces.
    t = np.maximum(2.0 - a, 0.0)
    q = np.maximum(1.0 - a, 0.0)
    out = t * t * t
    out -= 4.0 * (q * q * q)
    out /= 6.0
    return out


@dataclass(frozen=True, eq=False)
class LatticePull:
    """Free-form (lattice) deformation displacing one control point.

    The lattice is an axis-aligned (world axes) box of ``lattice_size_mm`` centred on
    ``center_mm`` with ``n_control`` control points per axis, spaced
    ``h = lattice_size_mm / (n_control - 1)``. The field is a tensor-product
    **uniform (unclamped) cubic B-spline** over those nodes: with only the centre node
    displaced (by ``c``),

        u(X, f) = f * c * B(dx / h_x) * B(dy / h_y) * B(dz / h_z),  dX = X - center_mm.

    The centre node's basis has support ``|dX_a| < 2 h_a``; for the default 5 nodes per
    axis that is exactly the box, so the field is C2 everywhere, falls to zero
    smoothly (value, slope and curvature) at the box boundary and is exactly zero
    outside it. More nodes (odd, >= 5) make the falloff end inside the box.

    Normalization: Blender's lattice moves the control point by ``n`` mm, which moves
    the material point at the centre by only ``B(0)^3 n = (2/3)^3 n ~ 0.30 n``. With
    ``normalization="material"`` (default) the control displacement is scaled by
    ``1 / B(0)^3`` so that the material point at ``center_mm`` moves by exactly
    ``magnitude_mm`` at ``fraction = 1``: the nominal ``n`` mm is the actual peak
    displacement (every other point moves less). ``normalization="control"`` displaces
    the control point by ``magnitude_mm``, as Blender does.

    The mapping ``X -> X + u`` stays one-to-one (no fold) while the peak displacement
    is below about the node spacing ``h`` (peak gradient ``|du/dX| = peak / h``). A
    16 mm lattice (``h = 4`` mm) would fold space near the centre for a 5 mm pull,
    which a silicone phantom cannot do; the ``pull`` condition therefore uses a 32 mm
    lattice (``h = 8`` mm), one-to-one for every nominal pull up to 5 mm.

    Attributes
    ----------
    center_mm : ndarray, shape (3,)
        Box centre = displaced control node (mm).
    direction : ndarray, shape (3,)
        Pull direction (normalized on construction).
    magnitude_mm : float
        Peak material (or control, see ``normalization``) displacement (mm).
    lattice_size_mm : tuple of float
        Box edge lengths (mm) along x, y, z.
    n_control : tuple of int
        Control points per axis (odd, >= 5, so one node is the box centre).
    normalization : {"material", "control"}
    """

    center_mm: np.ndarray
    direction: np.ndarray
    magnitude_mm: float
    lattice_size_mm: tuple = (16.0, 16.0, 16.0)
    n_control: tuple = (5, 5, 5)
    normalization: str = "material"
    _spacing_mm: np.ndarray = field(init=False, repr=False)
    _control_mm: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        center = np.asarray(self.center_mm, dtype=np.float64).reshape(3)
        direction = np.asarray(self.direction, dtype=np.float64).reshape(3)
        norm = float(np.linalg.norm(direction))
        if not norm > 0:
            raise ValueError("direction must be a non-zero vector")
        direction = direction / norm
        size = np.broadcast_to(np.asarray(self.lattice_size_mm, dtype=np.float64), (3,))
        counts = np.broadcast_to(np.asarray(self.n_control), (3,))
        if np.any(size <= 0):
            raise ValueError(f"lattice_size_mm must be > 0, got {self.lattice_size_mm}")
        if np.any(counts < 5) or np.any(counts % 2 != 1):
            # An even count has no node at the centre; 3 nodes would give the centre
            # basis a support wider than the box (non-zero outside it).
            raise ValueError(f"n_control must be odd and >= 5 per axis, got {self.n_control}")
        if self.normalization not in ("material", "control"):
            raise ValueError(f"normalization must be 'material' or 'control', "
                             f"got {self.normalization!r}")
        spacing = size / (counts - 1)
        control = float(self.magnitude_mm) * direction
        if self.normalization == "material":
            # Divide by the centre weight computed exactly as in displacement(), so the
            # material point at the centre moves by magnitude_mm to the last bit.
            control = control / float(np.prod(cubic_bspline(np.zeros(3))))
        for name, value in (("center_mm", center), ("direction", direction),
                            ("_spacing_mm", spacing), ("_control_mm", control)):
            value = np.array(value)
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "lattice_size_mm", tuple(float(x) for x in size))
        object.__setattr__(self, "n_control", tuple(int(x) for x in counts))
        object.__setattr__(self, "magnitude_mm", float(self.magnitude_mm))

    @property
    def control_displacement_mm(self) -> np.ndarray:
        """Displacement (mm), shape (3,), of the centre control node at ``fraction = 1``."""
        return self._control_mm

    def weight(self, points_mm: np.ndarray) -> np.ndarray:
        """Tensor-product B-spline weight of the centre node, shape (M,), in [0, 8/27]."""
        p = _as_points(points_mm)
        s = (p - self.center_mm) / self._spacing_mm
        b = cubic_bspline(s)
        return b[:, 0] * b[:, 1] * b[:, 2]

    def displacement(self, points_mm: np.ndarray, fraction: float) -> np.ndarray:
        """Displacement (mm) of rest points.

        Parameters
        ----------
        points_mm : ndarray, shape (M, 3)
            Rest (material) positions (mm).
        fraction : float
            Ramp fraction in [0, 1].

        Returns
        -------
        u : ndarray of float64, shape (M, 3)
            ``fraction * weight * control_displacement_mm`` (mm); exactly 0 outside the
            lattice box.
        """
        f = _check_fraction(fraction)
        w = self.weight(points_mm)
        return (f * w)[:, None] * self._control_mm[None, :]


@dataclass(frozen=True, eq=False)
class PlanarLattice:
    """Free-form deformation by a planar lattice of displaced control nodes.

    Nodes lie on a regular x-y grid, node ``(i, j)`` at
    ``origin_mm + spacing_mm * (i, j)``; the field is the tensor-product uniform
    (unclamped) cubic B-spline of their displacements and does not vary along z (the
    phantom is nearly planar, 7 mm thick against 45 x 50 mm, so a single layer of
    nodes in z describes a pull in its plane):

        u(X, f) = f * magnitude_mm * sum_ij c_ij B((x - x_i) / h) B((y - y_j) / h)

    with ``c_ij`` the control displacement per unit magnitude (mm per mm of pull). Each
    node reaches ``2 h``; beyond the grid's outermost reach the field is exactly 0.

    Attributes
    ----------
    origin_mm : ndarray, shape (2,)
        x, y of node ``(0, 0)`` (mm).
    spacing_mm : float
        Node spacing ``h`` (mm).
    control_mm : ndarray, shape (nx, ny, 3)
        Control displacements per unit magnitude (mm/mm).
    magnitude_mm : float
        Nominal pull ``n`` (mm): every displacement scales with it.
    """

    origin_mm: np.ndarray
    spacing_mm: float
    control_mm: np.ndarray
    magnitude_mm: float = 1.0

    def __post_init__(self):
        origin = np.asarray(self.origin_mm, dtype=np.float64).reshape(2)
        control = np.asarray(self.control_mm, dtype=np.float64)
        if control.ndim != 3 or control.shape[2] != 3 or min(control.shape[:2]) < 1:
            raise ValueError(f"control_mm must have shape (nx, ny, 3), got {control.shape}")
        if not np.all(np.isfinite(control)):
            raise ValueError("control_mm must be finite")
        if not float(self.spacing_mm) > 0:
            raise ValueError(f"spacing_mm must be > 0, got {self.spacing_mm}")
        for name, value in (("origin_mm", origin), ("control_mm", control)):
            value = np.array(value)
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "spacing_mm", float(self.spacing_mm))
        object.__setattr__(self, "magnitude_mm", float(self.magnitude_mm))

    def scaled(self, magnitude_mm: float) -> "PlanarLattice":
        """The same lattice at nominal pull ``magnitude_mm`` (mm)."""
        return PlanarLattice(self.origin_mm, self.spacing_mm, self.control_mm, magnitude_mm)

    def field(self, points_mm: np.ndarray) -> np.ndarray:
        """Displacement per unit magnitude (mm/mm), shape (M, 3), at rest points (M, 3)."""
        p = _as_points(points_mm)
        nx, ny = self.control_mm.shape[:2]
        s = (p[:, :2] - self.origin_mm) / self.spacing_mm
        # The four nodes per axis whose bases can be non-zero: floor(s) - 1 .. floor(s) + 2.
        base = np.floor(s).astype(np.int64) - 1
        offsets = np.arange(4)
        ix = base[:, 0:1] + offsets
        iy = base[:, 1:2] + offsets
        wx = cubic_bspline(s[:, 0:1] - ix) * ((ix >= 0) & (ix < nx))
        wy = cubic_bspline(s[:, 1:2] - iy) * ((iy >= 0) & (iy < ny))
        ix, iy = np.clip(ix, 0, nx - 1), np.clip(iy, 0, ny - 1)
        out = np.zeros((len(p), 3))
        # 16 gathers of (M, 3) rather than one of (M, 4, 4, 3): a quarter of the memory.
        for a in range(4):
            for b in range(4):
                out += (wx[:, a] * wy[:, b])[:, None] * self.control_mm[ix[:, a], iy[:, b]]
        return out

    def displacement(self, points_mm: np.ndarray, fraction: float) -> np.ndarray:
        """Displacement (mm) of rest points.

        Parameters
        ----------
        points_mm : ndarray, shape (M, 3)
            Rest (material) positions (mm).
        fraction : float
            Ramp fraction in [0, 1].

        Returns
        -------
        u : ndarray of float64, shape (M, 3)
            ``fraction * magnitude_mm * field(points_mm)`` (mm).
        """
        f = _check_fraction(fraction)
        return (f * self.magnitude_mm) * self.field(points_mm)

    def to_dict(self) -> dict:
        """Plain-data description (the layout of ``regional_pull_lattice.LATTICE``)."""
        return {"kind": "planar-cubic-bspline-lattice", "units": "mm; control in mm per mm of pull",
                "origin_mm": [float(x) for x in self.origin_mm], "spacing_mm": self.spacing_mm,
                "shape": list(self.control_mm.shape[:2]),
                "control_mm": self.control_mm.tolist()}

    @classmethod
    def from_dict(cls, doc, magnitude_mm: float = 1.0, *, where: str = "lattice") -> "PlanarLattice":
        """A lattice from :meth:`to_dict`'s layout at nominal pull ``magnitude_mm``.

        Raises
        ------
        ValueError
            Naming ``where`` and the missing or malformed field.
        """
        try:
            control = np.asarray(doc["control_mm"], dtype=np.float64)
            if list(control.shape[:2]) != list(doc["shape"]):
                raise ValueError(f"control_mm has shape {control.shape}, 'shape' says {doc['shape']}")
            return cls(doc["origin_mm"], doc["spacing_mm"], control, magnitude_mm)
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{where}: not a planar lattice ({type(exc).__name__}: {exc})") from exc


@lru_cache(maxsize=1)
def regional_pull() -> PlanarLattice:
    """The fitted ``pull`` lattice per mm of pull (cached)."""
    from vessel4d.synthetic import regional_pull_lattice

    return PlanarLattice.from_dict(regional_pull_lattice.LATTICE,
                                   where=regional_pull_lattice.__name__)


def make_deformation(condition: str, magnitude_mm: float | None = None,
                     phantom: Phantom | None = None) -> Deformation:
    """The known motion of one experimental condition.

    Parameters
    ----------
    condition : {"bulk", "pull", "bench-cervical", "bench-terminus"}
        See the module docstring.
    magnitude_mm : float, optional
        Peak displacement (mm) at the last frame; ``None`` takes
        ``DEFAULT_MAGNITUDE_MM[condition]``. For the lattice conditions this is the
        nominal pull: for ``pull`` the fitted field's scale (Table S2's response per mm),
        for the ``bench-*`` conditions the displacement of the material point at
        ``phantom.landmarks["pull_center"]``.
    phantom : Phantom, optional
        Supplies ``pull_center`` and ``pull_direction``; ``None`` uses the default
        ``build_phantom()`` (cached).

    Returns
    -------
    deformation : BulkTranslation, PlanarLattice or LatticePull
    """
    if condition not in CONDITIONS:
        raise ValueError(f"unknown condition {condition!r}; expected one of {CONDITIONS}")
    magnitude = DEFAULT_MAGNITUDE_MM[condition] if magnitude_mm is None else float(magnitude_mm)
    if condition == "bulk":
        return BulkTranslation(np.array([magnitude, 0.0, 0.0]))
    if condition == "pull":
        return regional_pull().scaled(magnitude)
    if phantom is None:
        phantom = build_phantom()
    size = LATTICE_SIZE_MM[condition]
    return LatticePull(phantom.landmarks["pull_center"], phantom.landmarks["pull_direction"],
                       magnitude, lattice_size_mm=(size, size, size))


def deform_points(deformation: Deformation, points_mm: np.ndarray, n_frames: int) -> np.ndarray:
    """Positions of material points in every frame of the linear ramp.

    Parameters
    ----------
    deformation : Deformation
    points_mm : ndarray, shape (M, 3)
        Rest (material) positions (mm).
    n_frames : int
        Number of frames T (>= 2); frame t uses ``fraction = t / (T - 1)``.

    Returns
    -------
    positions : ndarray of float64, shape (T, M, 3)
        ``points + u(points, t / (T - 1))`` (mm); frame 0 equals ``points`` exactly.
    """
    p = _as_points(points_mm)
    n_frames = int(n_frames)
    if n_frames < 2:
        raise ValueError(f"n_frames must be >= 2, got {n_frames}")
    out = np.empty((n_frames, len(p), 3))
    out[0] = p
    for t in range(1, n_frames):
        out[t] = p + deformation.displacement(p, t / (n_frames - 1))
    return out
