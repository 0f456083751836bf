"""ChArUco calibration board: geometry, texture and detection from one ``cv2.aruco.CharucoBoard``.

The board frame follows OpenCV's board convention: origin at the outer corner of the first
square (top-left of the printed image), x to the right along the squares, y down the image,
z into the board (away from a camera that sees the printed face). Chessboard corner ``k`` sits at
``board.getChessboardCorners()[k]`` in this frame, [m].

The texture is generated from the same board object that detects it (OpenCV changed the layout
of boards with an even number of rows between versions; one object for both sides keeps them
consistent).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, cast

import cv2
import mujoco
import numpy as np
from numpy.typing import NDArray

from visionsync.errors import ConfigError

if TYPE_CHECKING:
    from cv2.typing import MatLike

__all__ = ["CharucoSpec", "BoardDetection", "CharucoTarget", "DICTIONARIES"]

#: ArUco dictionaries a board may use (name -> OpenCV id).
DICTIONARIES: dict[str, int] = {
    name: int(getattr(cv2.aruco, name))
    for name in (
        "DICT_4X4_50", "DICT_4X4_100", "DICT_4X4_250", "DICT_5X5_50", "DICT_5X5_100",
        "DICT_5X5_250", "DICT_6X6_50", "DICT_6X6_250", "DICT_ARUCO_ORIGINAL",
    )
}


@dataclass(frozen=True)
class CharucoSpec:
    """Layout of a ChArUco board.

    Attributes:
        squares_x: squares along the board's x axis (columns).
        squares_y: squares along the board's y axis (rows).
        square_length: side of one chessboard square [m].
        marker_length: side of one ArUco marker inside a white square [m].
        dictionary: ArUco dictionary name, one of :data:`DICTIONARIES`.
        px_per_square: texture resolution [texel per square].
        margin_squares: white quiet zone around the board, in squares.
    """

    squares_x: int = 10
    squares_y: int = 8
    square_length: float = 0.045
    marker_length: float = 0.034
    dictionary: str = "DICT_5X5_100"
    px_per_square: int = 128
    margin_squares: float = 0.5

    def __post_init__(self) -> None:
        if self.squares_x < 3 or self.squares_y < 3:
            raise ConfigError(
                f"a ChArUco board needs at least 3x3 squares; got {self.squares_x}x{self.squares_y}"
            )
        if not 0 < self.marker_length < self.square_length:
            raise ConfigError(
                f"marker_length must lie in (0, square_length={self.square_length}); "
                f"got {self.marker_length}"
            )
        if self.dictionary not in DICTIONARIES:
            listed = ", ".join(DICTIONARIES)
            raise ConfigError(f"unknown ArUco dictionary {self.dictionary!r}; available: {listed}")
        needed = (self.squares_x * self.squares_y) // 2
        size = cv2.aruco.getPredefinedDictionary(DICTIONARIES[self.dictionary]).bytesList.shape[0]
        if needed > size:
            raise ConfigError(
                f"a {self.squares_x}x{self.squares_y} board needs {needed} markers but "
                f"{self.dictionary} holds {size}"
            )
        if self.px_per_square < 16 or self.margin_squares < 0:
            raise ConfigError("px_per_square must be >= 16 and margin_squares >= 0")

    @property
    def margin_px(self) -> int:
        """Quiet-zone width in texels."""
        return int(round(self.margin_squares * self.px_per_square))

    @property
    def size(self) -> tuple[float, float]:
        """Printed size of the board including its quiet zone, (width, height), [m]."""
        m = 2 * self.margin_px / self.px_per_square * self.square_length
        return (self.squares_x * self.square_length + m, self.squares_y * self.square_length + m)

    def to_dict(self) -> dict[str, object]:
        """Plain-value description (for calibration files and reports)."""
        return {
            "squares_x": self.squares_x, "squares_y": self.squares_y,
            "square_length": self.square_length, "marker_length": self.marker_length,
            "dictionary": self.dictionary,
        }


@dataclass(frozen=True)
class BoardDetection:
    """ChArUco corners found in one image.

    Attributes:
        ids: chessboard-corner ids, shape (N,), int.
        pixels: corner pixels (OpenCV convention: pixel centres at integers), shape (N, 2), [px].
        points_board: the same corners in the board frame, shape (N, 3), [m].
        marker_ids: ids of the ArUco markers decoded, shape (M,), int.
    """

    ids: NDArray[np.int32]
    pixels: NDArray[np.float64]
    points_board: NDArray[np.float64]
    marker_ids: NDArray[np.int32]

    @property
    def count(self) -> int:
        """Number of chessboard corners found."""
        return int(self.ids.shape[0])


class CharucoTarget:
    """A ChArUco board: the OpenCV board object, its texture and its detector.

    Args:
        spec: board layout.
    """

    def __init__(self, spec: CharucoSpec | None = None):
        self.spec = spec or CharucoSpec()
        s = self.spec
        self.dictionary = cv2.aruco.getPredefinedDictionary(DICTIONARIES[s.dictionary])
        self.board = cv2.aruco.CharucoBoard(
            (s.squares_x, s.squares_y), s.square_length, s.marker_length, self.dictionary
        )
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
        charuco_params = cv2.aruco.CharucoParameters()
        charuco_params.minMarkers = 2
        self.detector = cv2.aruco.CharucoDetector(self.board, charuco_params, params)

    @cached_property
    def corners_board(self) -> NDArray[np.float64]:
        """All chessboard corners in the board frame, shape ((sx-1)(sy-1), 3), [m]."""
        return np.asarray(self.board.getChessboardCorners(), dtype=np.float64).reshape(-1, 3)

    def texture(self) -> NDArray[np.uint8]:
        """Grey image of the board with its quiet zone, shape (H, W), uint8.

        Texel (i, j) covers the board-frame square ``[j, j+1] x [i, i+1]`` texels, shifted by the
        margin: a board point (x, y) [m] lies at texel coordinate ``margin + x / square * px``.
        """
        s = self.spec
        p, m = s.px_per_square, s.margin_px
        size = (s.squares_x * p + 2 * m, s.squares_y * p + 2 * m)
        img = self.board.generateImage(size, marginSize=m, borderBits=1)
        return np.asarray(img, dtype=np.uint8)

    def detect(self, image: NDArray[np.uint8]) -> BoardDetection:
        """Find the board's chessboard corners in ``image`` (grey or RGB, shape (H, W[, 3])).

        Returns a detection with zero corners when the board is not seen.
        """
        grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
        ch_corners, ch_ids, _, marker_ids = self.detector.detectBoard(grey)
        if ch_ids is None or len(ch_ids) == 0:
            empty = np.zeros(0, dtype=np.int32)
            mids = empty if marker_ids is None else np.asarray(marker_ids, np.int32).reshape(-1)
            return BoardDetection(empty, np.zeros((0, 2)), np.zeros((0, 3)), mids)
        ids = np.asarray(ch_ids, dtype=np.int32).reshape(-1)
        # The stubs give Board's signature (a sequence of marker-corner arrays); a CharucoBoard
        # takes the (N, 1, 2) array of ChArUco corners itself (OpenCV's documentation).
        corners = cast("Sequence[MatLike]", ch_corners)
        obj, img = self.board.matchImagePoints(corners, ch_ids.reshape(-1, 1))
        return BoardDetection(
            ids=ids,
            pixels=np.asarray(img, dtype=np.float64).reshape(-1, 2),
            points_board=np.asarray(obj, dtype=np.float64).reshape(-1, 3),
            marker_ids=np.asarray(marker_ids, dtype=np.int32).reshape(-1),
        )


def add_board_body(
    spec: mujoco.MjSpec, target: CharucoTarget, name: str = "charuco", thickness: float = 0.004
) -> mujoco.MjsBody:
    """Add ``target`` to ``spec`` as a mocap body ``name`` whose frame is the board frame.

    The printed face is the board's -z face (towards a camera that sees the board as printed);
    a site ``name`` marks the board frame. Helper geoms are not collidable and weigh nothing.

    Returns:
        The body added (move it through ``data.mocap_pos`` / ``data.mocap_quat``).
    """
    tex_img = target.texture()
    h, w = tex_img.shape
    # MuJoCo stores 2D texture rows bottom-first (OpenGL): flip so the face shows the board as
    # printed (checked against the board pose: detected corners fall on their projections).
    rgb = np.repeat(np.flipud(tex_img)[:, :, None], 3, axis=2)
    tex = spec.add_texture(name=f"{name}_tex", type=mujoco.mjtTexture.mjTEXTURE_2D)
    tex.width, tex.height, tex.nchannel = w, h, 3
    tex.data = np.ascontiguousarray(rgb).tobytes()
    mat = spec.add_material(name=f"{name}_mat")
    mat.textures[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = f"{name}_tex"
    mat.texuniform = False
    mat.texrepeat = [1, 1]
    mat.specular = 0.0
    mat.shininess = 0.0
    mat.reflectance = 0.0
    body = spec.worldbody.add_body(name=name, mocap=True)
    width, height = target.spec.size
    margin = target.spec.margin_px / target.spec.px_per_square * target.spec.square_length
    body.add_geom(
        name=f"{name}_board", type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[width / 2, height / 2, thickness / 2],
        pos=[width / 2 - margin, height / 2 - margin, thickness / 2],
        material=f"{name}_mat", contype=0, conaffinity=0, mass=0, group=1,
    )
    body.add_site(name=name, size=[0.005, 0, 0], group=5)
    return body
