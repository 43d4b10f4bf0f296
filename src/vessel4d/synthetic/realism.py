"""Photographs of calibration boards as a lab takes them, for testing the calibration.

A second image formation, independent of :func:`vessel4d.synthetic.render.render_chessboard`
(analytic ray-plane albedo): a printed board is drawn as a texture (paper grain, ink that
is not quite black, a hand-drawn ink blob of random shape at a random offset beside one
corner), then photographed by a random pinhole camera with radial distortion by
inverse-mapping every pixel of a 2x supersampled image onto the paper
(``cv2.undistortPoints`` + the plane homography, ``cv2.remap``), and degraded the way
real cameras degrade it: seen through the translucent paper from behind (mirrored,
blurred, the ink washed out), uneven light, vignetting, glare, white-balance error,
defocus, sensor noise, JPEG, and objects occluding part of the scene.

Everything is drawn from one ``numpy.random.Generator``, so a seed gives the same
photographs. :func:`random_rig_photos` makes a random board and a rig of cameras around
it with the ground truth to score a calibration against.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vessel4d.synthetic.cameras import look_at

__all__ = ["BoardPrint", "PhotoCamera", "RigPhotos", "photograph", "random_board",
           "random_camera", "random_lens", "random_rig_photos"]

#: Nominal RGB (0..1) of the ink colours the boards are marked with.
INK_RGB = {"blue": (0.12, 0.25, 0.75), "red": (0.8, 0.1, 0.1), "green": (0.1, 0.55, 0.2)}
_BOARDS = ((7, 5), (6, 4), (8, 5), (9, 6), (7, 4), (5, 3))
# Pixel step of the exactly computed camera -> board map (interpolated in between).
_MAP_STEP = 4
_CORNER_SIGNS = {"first": (-1, -1), "x_end": (1, -1), "y_end": (-1, 1), "last": (1, 1)}


@dataclass(frozen=True)
class BoardPrint:
    """A printed chessboard with a hand-made orientation mark, in the board frame (mm).

    The frame is :class:`vessel4d.calibrate.Board`'s: origin at the centre of the
    squares, x along the side with ``inner_corners[0] + 1`` squares, z the normal.

    Attributes
    ----------
    inner_corners : (int, int)
    square_mm : float
    first_square : {"black", "white"}
        Colour of square (0, 0) at the (-x, -y) corner.
    marker : str
        Ink colour name (a key of :data:`INK_RGB`).
    marker_corner : str
        Corner the mark sits beside (``first``, ``x_end``, ``y_end``, ``last``).
    blob_mm : ndarray, shape (K, 2)
        Outline of the ink blob, mm.
    ink_rgb : ndarray, shape (3,)
        The ink's colour, 0..1.
    paper_half_mm : ndarray, shape (2,)
        Half size of the paper sheet, mm.
    """

    inner_corners: tuple
    square_mm: float
    first_square: str
    marker: str
    marker_corner: str
    blob_mm: np.ndarray
    ink_rgb: np.ndarray
    paper_half_mm: np.ndarray

    @property
    def half_squares_mm(self) -> np.ndarray:
        """Half size of the squared area, mm, shape (2,)."""
        return 0.5 * self.square_mm * (np.asarray(self.inner_corners) + 1.0)

    def object_points(self) -> np.ndarray:
        """Inner corners, row-major (rows = y), mm, shape (N, 3)."""
        nx, ny = self.inner_corners
        half = self.half_squares_mm
        xs = np.arange(1, nx + 1) * self.square_mm - half[0]
        ys = np.arange(1, ny + 1) * self.square_mm - half[1]
        gx, gy = np.meshgrid(xs, ys)
        return np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1)


@dataclass(frozen=True)
class PhotoCamera:
    """A pinhole camera with radial distortion (OpenCV model), world = board frame.

    Attributes
    ----------
    K : ndarray, shape (3, 3)
    dist : ndarray, shape (5,)
    R_cam_world : ndarray, shape (3, 3)
    t_cam_world : ndarray, shape (3,)
        mm.
    size : (int, int)
        ``(width, height)``, px.
    """

    K: np.ndarray
    dist: np.ndarray
    R_cam_world: np.ndarray
    t_cam_world: np.ndarray
    size: tuple

    @property
    def centre(self) -> np.ndarray:
        """Camera centre in board mm, shape (3,)."""
        return -self.R_cam_world.T @ self.t_cam_world

    def project(self, points_mm: np.ndarray) -> np.ndarray:
        """Project board-frame points (M, 3) to px (M, 2)."""
        rvec = cv2.Rodrigues(self.R_cam_world)[0]
        uv, _ = cv2.projectPoints(np.asarray(points_mm, dtype=np.float64), rvec,
                                  self.t_cam_world, self.K, self.dist)
        return uv.reshape(-1, 2)


def _blob_outline(rng: np.random.Generator, radius_mm: float) -> np.ndarray:
    """An irregular closed outline: a star-shaped radius function, maybe two lobes."""
    theta = np.linspace(0.0, 2 * np.pi, 96, endpoint=False)
    r = np.ones_like(theta)
    for k in range(2, 6):
        r += rng.uniform(0.0, 0.25 / k * 2) * np.cos(k * theta + rng.uniform(0, 2 * np.pi))
    aspect = rng.uniform(0.55, 1.0)
    pts = np.column_stack([r * np.cos(theta), aspect * r * np.sin(theta)]) * radius_mm
    angle = rng.uniform(0, np.pi)
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    return pts @ rot.T


def random_board(rng: np.random.Generator, *, round_dot: bool = False) -> BoardPrint:
    """A random board: size, squares, first square's colour, ink and where the blob is.

    The blob's centre lies 0.3 to 2 squares from its corner, in the quadrant outside
    the squared area, and no part of it touches the squares.

    Parameters
    ----------
    rng : numpy.random.Generator
    round_dot : bool
        A round printed dot instead of an ink blob.

    Returns
    -------
    BoardPrint
    """
    nx, ny = _BOARDS[rng.integers(len(_BOARDS))]
    square = float(rng.uniform(5.0, 12.0))
    half = 0.5 * square * np.array([nx + 1.0, ny + 1.0])
    marker = ("blue", "blue", "blue", "red", "green")[rng.integers(5)]
    corner = tuple(_CORNER_SIGNS)[rng.integers(4)]
    sx, sy = _CORNER_SIGNS[corner]
    while True:
        distance = rng.uniform(0.3, 2.0) * square
        angle = rng.uniform(0.1, 0.5 * np.pi - 0.1)  # strictly outside the squares
        radius = rng.uniform(0.2, 0.5) * square
        if round_dot:
            theta = np.linspace(0, 2 * np.pi, 64, endpoint=False)
            outline = radius * np.column_stack([np.cos(theta), np.sin(theta)])
        else:
            outline = _blob_outline(rng, radius)
        centre = np.array([sx * (half[0] + distance * np.cos(angle)),
                           sy * (half[1] + distance * np.sin(angle))])
        blob = outline + centre
        on_squares = (np.abs(blob[:, 0]) < half[0]) & (np.abs(blob[:, 1]) < half[1])
        if not on_squares.any():
            break
    ink = np.clip(np.asarray(INK_RGB[marker]) * rng.uniform(0.8, 1.2, 3), 0, 1)
    paper = half + square * rng.uniform(2.5, 4.0, 2)
    return BoardPrint((nx, ny), square, ("black", "white")[rng.integers(2)], marker, corner,
                      blob, ink, paper)


def random_lens(rng: np.random.Generator, size: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Random intrinsics: focal 0.9-2.2 image widths, principal point within 3 % of the
    centre, square pixels, radial k1 in [-0.12, 0.05]; returns ``(K (3, 3), dist (5,))``."""
    w, h = size
    f = rng.uniform(0.9, 2.2) * w
    K = np.array([[f, 0, (w - 1) / 2 + rng.uniform(-0.03, 0.03) * w],
                  [0, f, (h - 1) / 2 + rng.uniform(-0.03, 0.03) * h], [0, 0, 1.0]])
    return K, np.array([rng.uniform(-0.12, 0.05), 0.0, 0.0, 0.0, 0.0])


def random_camera(
    rng: np.random.Generator,
    board: BoardPrint,
    *,
    size: tuple = (800, 600),
    behind: bool | None = None,
    lens: tuple | None = None,
    max_tilt_deg: float = 60.0,
    min_mark_px: float = 120.0,
    tries: int = 200,
) -> PhotoCamera:
    """A random camera that sees the whole squared area and at least 40 % of the blob.

    Parameters
    ----------
    rng : numpy.random.Generator
    board : BoardPrint
    size : (int, int)
        Image ``(width, height)``, px.
    behind : bool, optional
        Camera on the -z side (sees the board through the paper); random by default.
    lens : (K (3, 3), dist (5,)), optional
        Intrinsics to use (a rig of identical cameras); random by default.
    max_tilt_deg : float
        Largest angle between the optical axis and the board normal.
    min_mark_px : float
        Least image area of the mark's visible part, px (a mark of a few pixels is
        not a mark: a lab draws it large enough to see).
    tries : int

    Returns
    -------
    PhotoCamera
    """
    w, h = size
    half = board.half_squares_mm
    outer = np.array([[sx * half[0], sy * half[1], 0.0] for sx in (-1, 1) for sy in (-1, 1)])
    side = (-1.0 if rng.random() < 0.5 else 1.0) if behind is None else (-1.0 if behind else 1.0)
    for _ in range(tries):
        K, dist = random_lens(rng, size) if lens is None else lens
        f = K[0, 0]
        tilt = np.deg2rad(rng.uniform(5.0, max_tilt_deg))
        azimuth = rng.uniform(0, 2 * np.pi)
        # Distance so the board spans 35-75 % of the image's short side.
        span = 2 * float(np.linalg.norm(half))
        distance = f * span / (rng.uniform(0.35, 0.75) * min(w, h))
        direction = np.array([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth),
                              side * np.cos(tilt)])
        target = np.array([*(rng.uniform(-0.3, 0.3, 2) * half), 0.0])
        up = rng.normal(size=3)
        R, t = look_at(target + distance * direction, target, up=up)
        cam = PhotoCamera(K, dist, R, t, (w, h))
        uv = cam.project(outer)
        margin = 0.02 * min(w, h)
        if not ((uv[:, 0] > margin) & (uv[:, 0] < w - 1 - margin)
                & (uv[:, 1] > margin) & (uv[:, 1] < h - 1 - margin)).all():
            continue
        blob = cam.project(np.column_stack([board.blob_mm, np.zeros(len(board.blob_mm))]))
        inside = (blob[:, 0] >= 0) & (blob[:, 0] < w) & (blob[:, 1] >= 0) & (blob[:, 1] < h)
        area = cv2.contourArea(blob.astype(np.float32)) * inside.mean()
        if inside.mean() >= 0.4 and area >= min_mark_px:
            return cam
    raise RuntimeError("random_camera: no camera found that sees the board and its mark")


def _paper_texture(rng: np.random.Generator, shape: tuple) -> np.ndarray:
    """Multiplicative paper grain in ~[0.85, 1.05]: fibres and blotches, shape (h, w)."""
    h, w = shape
    fine = cv2.GaussianBlur(rng.standard_normal((h, w), dtype=np.float32), (0, 0), 1.0)
    coarse = rng.standard_normal((max(h // 40, 2), max(w // 40, 2)), dtype=np.float32)
    coarse = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    return 0.97 + 0.02 * fine + 0.025 * coarse


def _board_texture(rng, board: BoardPrint, px_per_mm: float, behind: bool):
    """RGB texture of the paper sheet (0..1, float32) and the mm -> texture px mapping."""
    half = board.paper_half_mm
    w, h = (int(np.ceil(2 * half[0] * px_per_mm)), int(np.ceil(2 * half[1] * px_per_mm)))
    xs = (np.arange(w) + 0.5) / px_per_mm - half[0]
    ys = (np.arange(h) + 0.5) / px_per_mm - half[1]
    sq = board.half_squares_mm
    ix = np.where(np.abs(xs) < sq[0], np.floor((xs + sq[0]) / board.square_mm), -1)
    iy = np.where(np.abs(ys) < sq[1], np.floor((ys + sq[1]) / board.square_mm), -1)
    inside = (ix[None, :] >= 0) & (iy[:, None] >= 0)
    first = ((ix[None, :] + iy[:, None]).astype(np.int64) % 2) == 0
    black = inside & (first if board.first_square == "black" else ~first)
    paper_rgb = (np.array([0.93, 0.91, 0.86]) * rng.uniform(0.95, 1.05, 3)).astype(np.float32)
    tex = paper_rgb * _paper_texture(rng, (h, w))[..., None]
    ink_black = rng.uniform(0.04, 0.18)
    tex[black] = ink_black * (1 + 0.15 * rng.standard_normal((int(black.sum()), 1),
                                                             dtype=np.float32))
    blob = np.round((board.blob_mm + half) * px_per_mm - 0.5).astype(np.int32)
    ink = np.asarray(board.ink_rgb, dtype=np.float32)
    if behind:
        # Through the paper the ink is paler: a quarter of the paper's colour mixed in
        # brings the blue ink's saturation from the front views' ~0.75 to ~0.57, as
        # in the real through-paper view (cam2 of resources/real_calibration).
        ink = 0.75 * ink + 0.25 * paper_rgb
    # The ink only within the blob's bounding box (plus the blur's reach).
    sigma = 0.3 * px_per_mm + 0.5
    pad = int(np.ceil(3 * sigma)) + 1
    x0, y0 = np.maximum(blob.min(axis=0) - pad, 0)
    x1, y1 = np.minimum(blob.max(axis=0) + pad + 1, [w, h])
    mask = np.zeros((y1 - y0, x1 - x0), dtype=np.float32)
    cv2.fillPoly(mask, [blob - [x0, y0]], 1.0)
    density = cv2.GaussianBlur(mask, (0, 0), sigma)[..., None] * rng.uniform(0.85, 1.0)
    patch = tex[y0:y1, x0:x1]
    tex[y0:y1, x0:x1] = patch * (1 - density) + (ink * patch / paper_rgb) * density
    if behind:
        tex = cv2.GaussianBlur(tex, (0, 0), 0.25 * px_per_mm + 0.5)
        # Backlit paper: the white glows, the black squares are greyer.
        tex = 0.08 + 0.92 * tex
    return np.clip(tex, 0, 1), half, px_per_mm


def photograph(
    board: BoardPrint,
    camera: PhotoCamera,
    rng: np.random.Generator,
    *,
    supersample: int = 2,
    occlusion: bool = True,
) -> np.ndarray:
    """A realistic photograph of ``board`` by ``camera``.

    Parameters
    ----------
    board : BoardPrint
    camera : PhotoCamera
    rng : numpy.random.Generator
    supersample : int
        Samples per pixel side (anti-aliasing).
    occlusion : bool
        Allow objects occluding part of the scene (never the squares or the whole mark).

    Returns
    -------
    ndarray, shape (H, W, 3), uint8
        RGB.
    """
    w, h = camera.size
    s = int(supersample)
    behind = camera.centre[2] < 0
    # Texture resolution ~ one texel per supersampled pixel at the board centre.
    depth = float(camera.t_cam_world[2])
    px_per_mm = float(np.clip(s * camera.K[0, 0] / depth, 2.0, 20.0))
    tex, half, ppm = _board_texture(rng, board, px_per_mm, behind)
    # Supersampled pixel -> undistorted ray -> board plane (z = 0), computed on a grid
    # every _MAP_STEP pixels and interpolated: the mapping is smooth (0.002 px off).
    W, H = w * s, h * s
    gu = np.arange(0, W + _MAP_STEP, _MAP_STEP, dtype=np.float64)
    gv = np.arange(0, H + _MAP_STEP, _MAP_STEP, dtype=np.float64)
    us, vs = np.meshgrid((gu + 0.5) / s - 0.5, (gv + 0.5) / s - 0.5)
    pts = np.stack([us.ravel(), vs.ravel()], axis=1)[:, None, :]
    norm = cv2.undistortPoints(pts, camera.K, camera.dist).reshape(-1, 2)
    R, t = camera.R_cam_world, camera.t_cam_world
    A = np.column_stack([R[:, 0], R[:, 1], t])  # board (x, y, 1) -> camera
    hom = np.column_stack([norm, np.ones(len(norm))]) @ np.linalg.inv(A).T
    front = hom[:, 2] > 0
    bx = (hom[:, 0] / np.where(front, hom[:, 2], 1.0)).reshape(len(gv), len(gu))
    by = (hom[:, 1] / np.where(front, hom[:, 2], 1.0)).reshape(len(gv), len(gu))
    bx[~front.reshape(bx.shape)] = 1e6
    # Bilinear upsampling between the grid nodes (pixel k sits at node k / step).
    fine_u = np.broadcast_to(np.arange(W, dtype=np.float32) / _MAP_STEP, (H, W))
    fine_v = np.broadcast_to((np.arange(H, dtype=np.float32) / _MAP_STEP)[:, None], (H, W))
    bx = cv2.remap(bx.astype(np.float32), fine_u, fine_v, cv2.INTER_LINEAR)
    by = cv2.remap(by.astype(np.float32), fine_u, fine_v, cv2.INTER_LINEAR)
    map_x = ((bx + half[0]) * ppm - 0.5).astype(np.float32)
    map_y = ((by + half[1]) * ppm - 0.5).astype(np.float32)
    on_paper = (np.abs(bx) < half[0]) & (np.abs(by) < half[1])
    img = cv2.remap(tex, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    # Around the paper: a table or the rig, a dim textured background.
    tint = (rng.uniform(0.15, 0.45) * (1 + rng.uniform(-0.25, 0.25, 3))).astype(np.float32)
    background = cv2.resize(_paper_texture(rng, (h, w)), (w * s, h * s))[..., None] * tint
    img = np.where(on_paper[..., None], img, background).astype(np.float32)
    if occlusion and rng.random() < 0.5:
        img = _occlude(rng, img, board, camera, s)
    img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    return _degrade(rng, img, camera)


def _occlude(rng, img, board, camera, s):
    """A dark object over part of the image, never over the squares or the whole mark."""
    h, w = img.shape[:2]
    half = board.half_squares_mm
    squares = camera.project(np.array([[sx * half[0], sy * half[1], 0.0]
                                       for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]))
    keep = np.zeros((h, w), dtype=np.uint8)
    cv2.fillPoly(keep, [np.round((squares + 0.5) * s - 0.5).astype(np.int32)], 1)
    keep = cv2.dilate(keep, np.ones((5 * s, 5 * s), np.uint8))
    blob = camera.project(np.column_stack([board.blob_mm, np.zeros(len(board.blob_mm))]))
    centre = (blob.mean(axis=0) + 0.5) * s - 0.5
    for _ in range(20):
        corner = rng.uniform([0, 0], [w, h])
        size = rng.uniform(0.15, 0.45) * np.array([w, h])
        poly = corner + rng.uniform(-0.5, 0.5, (5, 2)) * size
        mask = np.zeros((h, w), dtype=np.uint8)
        cv2.fillPoly(mask, [np.round(poly).astype(np.int32)], 1)
        cu, cv = np.clip(np.round(centre).astype(int), 0, [w - 1, h - 1])
        if (mask & keep).any() or mask[cv, cu]:
            continue
        colour = rng.uniform(0.0, 0.25, 3)
        img = np.where(mask[..., None] > 0, colour * (0.8 + 0.4 * rng.random((h, w, 1))),
                       img).astype(np.float32)
        break
    return img


def _degrade(rng, img, camera) -> np.ndarray:
    """Light, optics and sensor: gradient, vignetting, glare, white balance, blur, noise,
    JPEG."""
    h, w = img.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    gx, gy = rng.uniform(-1, 1, 2)
    light = 1.0 + rng.uniform(0.0, 0.35) * (gx * (xx / w - 0.5) + gy * (yy / h - 0.5)) * 2
    r2 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / (0.25 * (w ** 2 + h ** 2))
    light *= 1.0 - rng.uniform(0.0, 0.35) * r2
    img = img * light[..., None] * rng.uniform(0.7, 1.1)
    if rng.random() < 0.6:
        cx, cy = rng.uniform([0, 0], [w, h])
        sx, sy = rng.uniform(0.04, 0.2, 2) * w
        glare = np.exp(-0.5 * (((xx - cx) / sx) ** 2 + ((yy - cy) / sy) ** 2))
        img = img + rng.uniform(0.1, 0.5) * glare[..., None]
    img = img * rng.uniform(0.88, 1.12, 3)  # white balance
    sigma = rng.uniform(0.0, 1.3)
    if sigma > 0.3:
        img = cv2.GaussianBlur(img, (0, 0), sigma)
    img = np.clip(img, 0, 1) * 255.0
    shot = rng.uniform(0.0, 0.6)
    img = img + rng.standard_normal(img.shape, dtype=np.float32) * np.sqrt(
        np.float32(rng.uniform(1, 25)) + np.float32(shot) * img)
    img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(60, 96))])
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


@dataclass(frozen=True)
class RigPhotos:
    """A random board seen by a random rig, with the ground truth.

    Attributes
    ----------
    board : BoardPrint
    cameras : tuple of PhotoCamera
    images : tuple of ndarray, shape (H, W, 3), uint8
    """

    board: BoardPrint
    cameras: tuple
    images: tuple

    def true_corners(self, camera: int) -> np.ndarray:
        """Board-order inner corners of one camera, px, shape (ny, nx, 2)."""
        nx, ny = self.board.inner_corners
        return self.cameras[camera].project(self.board.object_points()).reshape(ny, nx, 2)


def random_rig_photos(
    rng: np.random.Generator,
    *,
    n_cameras: int = 4,
    size: tuple = (800, 600),
    round_dot: bool = False,
) -> RigPhotos:
    """A random board photographed by a rig of ``n_cameras`` identical random cameras.

    Parameters
    ----------
    rng : numpy.random.Generator
    n_cameras : int
        At least one camera on each side of the board when ``n_cameras >= 2``.
    size : (int, int)
        Image size of every camera, px.
    round_dot : bool
        Mark with a round dot instead of an ink blob.

    Returns
    -------
    RigPhotos
    """
    for _ in range(50):
        board = random_board(rng, round_dot=round_dot)
        lens = random_lens(rng, size)
        try:
            cams = [random_camera(rng, board, size=size, lens=lens,
                                  behind=None if n_cameras < 2 or k >= 2 else bool(k))
                    for k in range(n_cameras)]
        except RuntimeError:
            continue  # this lens cannot see this board's mark large enough: draw again
        images = tuple(photograph(board, cam, rng) for cam in cams)
        return RigPhotos(board, tuple(cams), images)
    raise RuntimeError("random_rig_photos: no board and lens found that a rig can see")
