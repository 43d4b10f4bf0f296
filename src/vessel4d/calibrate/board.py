"""The calibration chessboard: geometry, square colours and orientation marker.

Board frame (as in :mod:`vessel4d.synthetic.render`): origin at the centre of the
squared area, x along the side with ``inner_corners[0] + 1`` squares, y along the
other side, z the board normal, mm. Inner corners are numbered row-major, rows = y
increasing (outer), columns = x increasing (inner); corner 0 is the inner corner
nearest the ``(-x, -y)`` outer corner of the squares. Square ``(i, j)`` (``i``
along x, ``j`` along y, both from the ``(-x, -y)`` corner) has the colour
``first_square`` when ``i + j`` is even.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from vessel4d.errors import InputError

__all__ = ["MARKER_CORNERS", "MARKER_HUES", "Board"]

#: Hue ranges (OpenCV 8-bit hue, 0..180, i.e. degrees / 2) of the supported marker
#: colours. Red wraps around 0, hence two ranges. Blue covers the synthetic marker
#: RGB (0.15, 0.35, 1.0) = hue 218 deg = 109 and common printed blues.
MARKER_HUES: dict[str, tuple[tuple[int, int], ...]] = {
    "red": ((0, 8), (172, 180)),
    "orange": ((9, 19),),
    "yellow": ((20, 34),),
    "green": ((35, 85),),
    "cyan": ((86, 99),),
    "blue": ((100, 130),),
    "magenta": ((131, 171),),
}

#: Outer corners of the squared area a marker may sit beyond, as board-axis signs.
#: ``"first"`` is the corner next to inner corner 0, ``"last"`` the one next to the
#: last inner corner.
MARKER_CORNERS: dict[str, tuple[int, int]] = {
    "first": (-1, -1),
    "x_end": (1, -1),
    "y_end": (-1, 1),
    "last": (1, 1),
}

_SQUARE_COLOURS = ("black", "white")


@dataclass(frozen=True)
class Board:
    """A planar chessboard with an optional coloured orientation dot.

    Attributes
    ----------
    inner_corners : (int, int)
        Inner corners along x and y (the authors' 8 x 6-square board: ``(7, 5)``).
    square_mm : float
        Side of one square, mm; sets the metric scale of the calibration.
    first_square : {"black", "white"}
        Colour of square (0, 0), at the most negative board x and y.
    marker : str or None
        Colour name of the orientation dot (a key of :data:`MARKER_HUES`), or None.
    marker_corner : str
        Outer corner the dot sits beyond (a key of :data:`MARKER_CORNERS`).
    marker_offset_mm : float
        Distance of the dot centre from that outer square corner along both board
        axes, mm (the dot is diagonally outside the squares).
    marker_radius_mm : float
        Dot radius, mm.
    kind : {"chessboard", "charuco"}
        Plain chessboard, or an OpenCV ChArUco board (``cv2.aruco.CharucoBoard``
        with ``squares`` squares; its corner ids give the order without ambiguity).
    aruco_dictionary : str
        Name of the ``cv2.aruco`` predefined dictionary of a ChArUco board.
    aruco_marker_mm : float or None
        ArUco marker side of a ChArUco board, mm (default 0.75 of the square).
    """

    inner_corners: tuple[int, int] = (7, 5)
    square_mm: float = 7.74375
    first_square: str = "black"
    marker: str | None = None
    marker_corner: str = "first"
    marker_offset_mm: float = 4.0
    marker_radius_mm: float = 3.0
    kind: str = "chessboard"
    aruco_dictionary: str = "DICT_4X4_50"
    aruco_marker_mm: float | None = None

    def __post_init__(self) -> None:
        try:
            nx, ny = (int(n) for n in self.inner_corners)
        except (TypeError, ValueError):
            raise InputError(
                f"board: inner_corners must be two integers, got {self.inner_corners!r}"
            ) from None
        if nx < 2 or ny < 2:
            raise InputError(f"board: inner_corners must both be >= 2, got {(nx, ny)}")
        if self.kind not in ("chessboard", "charuco"):
            raise InputError(f"board: type must be 'chessboard' or 'charuco', got {self.kind!r}")
        if self.kind == "charuco":
            import cv2

            if not hasattr(cv2.aruco, str(self.aruco_dictionary)):
                raise InputError(f"board: unknown ArUco dictionary {self.aruco_dictionary!r} "
                                 "(expected a cv2.aruco name such as 'DICT_4X4_50')")
        if nx == ny and self.kind == "chessboard":
            # A square grid can also be detected transposed; the four-order model of
            # vessel4d.calibrate.order does not cover that.
            raise InputError(
                f"board: inner_corners {(nx, ny)} is square; use a board with different "
                "corner counts along x and y"
            )
        object.__setattr__(self, "inner_corners", (nx, ny))
        if not float(self.square_mm) > 0:
            raise InputError(f"board: square_mm must be > 0, got {self.square_mm!r}")
        object.__setattr__(self, "square_mm", float(self.square_mm))
        if self.first_square not in _SQUARE_COLOURS:
            raise InputError(
                f"board: first_square must be one of {_SQUARE_COLOURS}, got {self.first_square!r}"
            )
        if self.marker is not None and self.marker not in MARKER_HUES:
            raise InputError(
                f"board: marker colour must be one of {sorted(MARKER_HUES)} or None, "
                f"got {self.marker!r}"
            )
        if self.marker_corner not in MARKER_CORNERS:
            raise InputError(
                f"board: marker_corner must be one of {sorted(MARKER_CORNERS)}, "
                f"got {self.marker_corner!r}"
            )
        if not float(self.marker_radius_mm) > 0 or not float(self.marker_offset_mm) >= 0:
            raise InputError("board: marker_radius_mm must be > 0 and marker_offset_mm >= 0")

    def charuco_board(self):
        """The ``cv2.aruco.CharucoBoard`` of a ChArUco board (mm units)."""
        import cv2

        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.aruco_dictionary))
        marker = self.aruco_marker_mm or 0.75 * self.square_mm
        return cv2.aruco.CharucoBoard(self.squares, self.square_mm, float(marker), dictionary)

    @property
    def squares(self) -> tuple[int, int]:
        """Squares along x and y (inner corners + 1)."""
        return self.inner_corners[0] + 1, self.inner_corners[1] + 1

    @property
    def n_corners(self) -> int:
        """Number of inner corners."""
        return self.inner_corners[0] * self.inner_corners[1]

    def half_extent_mm(self) -> np.ndarray:
        """Half side lengths (x, y) of the squared area, mm, shape (2,)."""
        return 0.5 * self.square_mm * np.asarray(self.squares, dtype=np.float64)

    def object_points(self) -> np.ndarray:
        """Inner corners in the board frame.

        Returns
        -------
        corners : ndarray, shape (ny * nx, 3), float64
            mm, z = 0, row-major (rows = y, columns = x, both increasing).
        """
        nx, ny = self.inner_corners
        half = self.half_extent_mm()
        xs = np.arange(1, nx + 1) * self.square_mm - half[0]
        ys = np.arange(1, ny + 1) * self.square_mm - half[1]
        gx, gy = np.meshgrid(xs, ys)
        return np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1)

    def square_is_first_colour(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Whether squares ``(i, j)`` have the colour of square (0, 0) (bool array)."""
        return (np.asarray(i) + np.asarray(j)) % 2 == 0

    def square_is_black(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Whether squares ``(i, j)`` (x, y indices from the (-x, -y) corner) are black."""
        same = self.square_is_first_colour(i, j)
        return same if self.first_square == "black" else ~same

    def marker_xy_mm(self) -> np.ndarray:
        """Board-frame centre of the marker dot, mm, shape (2,).

        ``(sx (half_x + offset), sy (half_y + offset))`` with the signs of
        :attr:`marker_corner`; for the paper's board and ``"first"``:
        ``(-34.975, -27.23125)``.
        """
        sx, sy = MARKER_CORNERS[self.marker_corner]
        half = self.half_extent_mm()
        return np.array([sx * (half[0] + self.marker_offset_mm),
                         sy * (half[1] + self.marker_offset_mm)])

    def to_json(self) -> str:
        """The board as canonical JSON (stored in ``calibration.h5``'s ``board`` attr)."""
        extra = {}
        if self.kind == "charuco":
            extra = {"aruco_dictionary": self.aruco_dictionary,
                     "aruco_marker_mm": float(self.aruco_marker_mm or 0.75 * self.square_mm)}
        return json.dumps({
            **extra,
            "type": self.kind,
            "inner_corners": list(self.inner_corners),
            "squares": list(self.squares),
            "square_mm": self.square_mm,
            "first_square": self.first_square,
            "origin": "centre of the squared area",
            "marker": None if self.marker is None else {
                "colour": self.marker, "corner": self.marker_corner,
                "offset_mm": float(self.marker_offset_mm),
                "radius_mm": float(self.marker_radius_mm),
                "xy_mm": self.marker_xy_mm().tolist()},
        }, sort_keys=True, separators=(",", ":"))
