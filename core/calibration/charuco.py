"""ChArUco calibration boards (OpenCV aruco): the board spec, its printable image, detection
and the board's pose in the camera frame.

Board frame (OpenCV's): origin at the outer top-left corner of the chessboard area, x along
the columns, y along the rows (both in the board plane), z = x × y pointing *into* the board
(away from a camera that sees its printed face). Metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cell.core.data import CameraIntrinsics
from cell.core.errors import ConfigError


@dataclass(frozen=True)
class CharucoBoardSpec:
    """A ChArUco board: ``squares_x`` × ``squares_y`` squares of ``square_length`` (m) with
    markers of ``marker_length`` (m) from the aruco ``dictionary``. The default (7 × 5, 40 mm
    squares, 30 mm markers, 5×5 markers) fits A4 paper: 280 × 200 mm."""

    squares_x: int = 7
    squares_y: int = 5
    square_length: float = 0.040
    marker_length: float = 0.030
    dictionary: str = "DICT_5X5_100"

    def validate(self) -> None:
        """Raise :class:`ConfigError` for an impossible board."""
        if self.squares_x < 3 or self.squares_y < 3:
            raise ConfigError("a ChArUco board needs at least 3 × 3 squares")
        if not 0 < self.marker_length < self.square_length:
            raise ConfigError("marker_length must be positive and smaller than square_length")
        if not hasattr(cv2.aruco, self.dictionary):
            raise ConfigError(f"unknown aruco dictionary {self.dictionary!r}")

    @property
    def size(self) -> tuple[float, float]:
        """Width (x) and height (y) of the chessboard area (m)."""
        return self.squares_x * self.square_length, self.squares_y * self.square_length

    @property
    def centre(self) -> np.ndarray:
        """Centre of the board in the board frame (m)."""
        w, h = self.size
        return np.array([w / 2, h / 2, 0.0])

    def outer_corners(self) -> np.ndarray:
        """The four corners of the chessboard area in the board frame (4×3, m)."""
        w, h = self.size
        return np.array([[0, 0, 0], [w, 0, 0], [w, h, 0], [0, h, 0]], dtype=np.float64)

    def board(self) -> "cv2.aruco.CharucoBoard":
        """The OpenCV board object."""
        self.validate()
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_length, self.marker_length, d)

    def image(self, pixels_per_metre: float = 5000.0, margin: float = 0.01) -> np.ndarray:
        """The printable board as a grey uint8 image with a white ``margin`` (m) on every side;
        ``pixels_per_metre`` sets the resolution (5000 = 0.2 mm per pixel; print at 100 %)."""
        w, h = self.size
        inner = (int(round(w * pixels_per_metre)), int(round(h * pixels_per_metre)))
        img = self.board().generateImage(inner, marginSize=0, borderBits=1)
        m = int(round(margin * pixels_per_metre))
        out = np.full((img.shape[0] + 2 * m, img.shape[1] + 2 * m), 255, np.uint8)
        out[m:m + img.shape[0], m:m + img.shape[1]] = img
        return out


@dataclass(frozen=True)
class BoardDetection:
    """The board seen in one image: ``T_cam_board`` (4×4, m), the number of ChArUco corners
    used, their RMS reprojection error (px), and the corners themselves (``ids``, ``pixels`` in
    OpenCV pixel coordinates, ``points`` in the board frame)."""

    T_cam_board: np.ndarray
    n_corners: int
    reprojection_rms_px: float
    ids: np.ndarray
    pixels: np.ndarray
    points: np.ndarray


def opencv_K(intrinsics: CameraIntrinsics) -> np.ndarray:
    """The OpenCV camera matrix of cell ``intrinsics``: OpenCV puts pixel centres at integer
    coordinates, cell at half-integers, so the principal point moves by −½ px."""
    K = intrinsics.K.copy()
    K[0, 2] -= 0.5
    K[1, 2] -= 0.5
    return K


class CharucoDetector:
    """Detects a :class:`CharucoBoardSpec` and estimates its pose (IPPE + Levenberg–Marquardt)."""

    def __init__(self, spec: CharucoBoardSpec, *, min_corners: int = 10) -> None:
        self.spec = spec
        self.board = spec.board()
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        self.detector = cv2.aruco.CharucoDetector(self.board, cv2.aruco.CharucoParameters(), params)
        self.min_corners = int(min_corners)
        self._points = np.asarray(self.board.getChessboardCorners(), dtype=np.float64).reshape(-1, 3)

    def detect(self, rgb: np.ndarray, intrinsics: CameraIntrinsics) -> BoardDetection | None:
        """The board's pose in the camera frame of ``rgb`` (H×W×3 uint8), or None when fewer
        than ``min_corners`` corners are found or the corners are degenerate (collinear)."""
        gray = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
        corners, ids, _, _ = self.detector.detectBoard(gray)
        if ids is None or len(ids) < self.min_corners:
            return None
        ids = np.asarray(ids, np.int64).reshape(-1)
        pix = corners.reshape(-1, 2).astype(np.float64)
        pts = self._points[ids]
        rows, cols = np.unique(ids // (self.spec.squares_x - 1)), np.unique(ids % (self.spec.squares_x - 1))
        if len(rows) < 2 or len(cols) < 2:
            return None
        K = opencv_K(intrinsics)
        ok, rvec, tvec = cv2.solvePnP(pts, pix, K, None, flags=cv2.SOLVEPNP_IPPE)
        if not ok:
            return None
        rvec, tvec = cv2.solvePnPRefineLM(pts, pix, K, None, rvec, tvec)
        proj, _ = cv2.projectPoints(pts, rvec, tvec, K, None)
        rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - pix) ** 2, axis=1))))
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(rvec)[0]
        T[:3, 3] = tvec.reshape(3)
        if T[2, 3] <= 0:
            return None
        return BoardDetection(T, int(len(ids)), rms, ids, pix, pts)
