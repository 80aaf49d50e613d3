"""ROS ``map_server`` maps: a ``map.yaml`` description and a PGM/PNG occupancy image.

Pixel semantics follow ``map_server``. With ``v`` the grey value (0-255; colour channels are
averaged, an alpha channel is ignored) the occupancy is ``p = (255 - v) / 255`` when
``negate == 0`` and ``p = v / 255`` otherwise; a pixel is occupied when ``p > occupied_thresh``,
free when ``p < free_thresh`` and unknown otherwise. In ``raw`` mode the (negated, if asked)
value is the occupancy in percent, ``p = v / 100``, and values above 100 are unknown. Unknown
counts as not free. The first image row is the northern-most one; the yaml ``origin`` is the
metric position of the south-west corner of the bottom-left pixel.

The pixels are then pooled into square cells of a whole number of pixels: a cell is free when at
least ``free_fraction`` of its pixels are free. Cell ``(0, 0)`` starts at the bottom-left pixel,
so the layout keeps the map frame; pixels past the last whole cell (north and east) are dropped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import yaml
from PIL import Image, UnidentifiedImageError

from shared.core.layout import BoolGrid
from shared.importers.text import read_text

FloatArray = npt.NDArray[np.float64]

MODES = ("trinary", "scale", "raw")
REQUIRED_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")
DEFAULT_FREE_FRACTION = 0.9
"""Share of a cell's pixels that must be free for the cell to be free: tolerates a few noisy
pixels while keeping cells that graze a wall blocked."""


class RosMapError(ValueError):
    """A ROS map could not be read; the message names the file and the problem."""


@dataclass(frozen=True)
class RosMapMeta:
    """The contents of a ``map.yaml``.

    Attributes:
        image: Path of the occupancy image (relative paths resolved against the yaml's folder).
        resolution_m: Side of one pixel, metres.
        origin_m: ``(x, y)`` metres of the south-west corner of the bottom-left pixel.
        negate: True when dark pixels are free.
        occupied_thresh: Occupancy above which a pixel is occupied, in ``[0, 1]``.
        free_thresh: Occupancy below which a pixel is free, in ``[0, 1]``.
        mode: ``trinary``, ``scale`` or ``raw``.
    """

    image: Path
    resolution_m: float
    origin_m: tuple[float, float]
    negate: bool
    occupied_thresh: float
    free_thresh: float
    mode: str = "trinary"


@dataclass(frozen=True, eq=False)
class RosGrid:
    """A ROS map pooled into layout cells.

    Attributes:
        free: ``(H, W)`` bool ``free[y, x]``, ``y = 0`` the southern-most row.
        cell_size_m: Side of one cell, metres.
        origin_m: ``(x, y)`` metres of the south-west corner of cell ``(0, 0)``.
    """

    free: BoolGrid
    cell_size_m: float
    origin_m: tuple[float, float]


def _number(raw: dict[str, object], key: str, source: str) -> float:
    value = raw[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise RosMapError(f"{source}: {key!r} must be a number, got {value!r}")
    return float(value)


def _origin(raw: dict[str, object], source: str) -> tuple[float, float]:
    value = raw["origin"]
    if not isinstance(value, list) or len(value) != 3:
        raise RosMapError(f"{source}: 'origin' must be a list [x, y, yaw], got {value!r}")
    x, y, yaw = (_number({"origin": v}, "origin", source) for v in value)
    if yaw != 0.0:
        raise RosMapError(f"{source}: origin yaw is {yaw}: rotated maps are not supported")
    return x, y


def _negate(raw: dict[str, object], source: str) -> bool:
    value = raw["negate"]
    if value not in (0, 1):  # True and False compare equal to 1 and 0
        raise RosMapError(f"{source}: 'negate' must be 0 or 1, got {value!r}")
    return bool(value)


def yaml_line(exc: yaml.YAMLError, text: str) -> int:
    """The 1-based line a YAML error points at (the first line when it points nowhere)."""
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    if mark is not None:
        return int(mark.line) + 1
    position = getattr(exc, "position", None)  # a reader error: a character YAML refuses
    return text.count("\n", 0, position) + 1 if isinstance(position, int) else 1


def yaml_problem(exc: yaml.YAMLError) -> str:
    """A YAML error's reason on one line, without the excerpt PyYAML draws under it."""
    problem = getattr(exc, "problem", None) or getattr(exc, "reason", None) or str(exc)
    context = getattr(exc, "context", None)
    return " ".join(f"{problem}{f' ({context})' if context else ''}".split())


def parse_map_yaml(
    text: str, source: str = "<map.yaml>", base_dir: Path | None = None
) -> RosMapMeta:
    """Parse a ``map.yaml``.

    Args:
        text: The yaml text.
        source: Name used in error messages.
        base_dir: Folder relative image paths are resolved against (default: as given).

    Returns:
        The description.

    Raises:
        RosMapError: on invalid yaml, a missing key, or a value of the wrong type or range.
    """
    try:
        raw: object = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise RosMapError(
            f"{source}:{yaml_line(exc, text)}: not valid YAML: {yaml_problem(exc)}"
        ) from None
    if not isinstance(raw, dict):
        raise RosMapError(f"{source}: expected 'key: value' lines, got {type(raw).__name__}")
    missing = [k for k in REQUIRED_KEYS if k not in raw]
    if missing:
        raise RosMapError(f"{source}: missing key(s) {', '.join(missing)}")
    image = raw["image"]
    if not isinstance(image, str) or not image.strip():
        raise RosMapError(f"{source}: 'image' must be a file name, got {image!r}")
    resolution = _number(raw, "resolution", source)
    if resolution <= 0:
        raise RosMapError(f"{source}: 'resolution' must be positive, got {resolution}")
    occupied, free = (_number(raw, k, source) for k in ("occupied_thresh", "free_thresh"))
    if not (0.0 <= free <= occupied <= 1.0):
        raise RosMapError(
            f"{source}: need 0 <= free_thresh <= occupied_thresh <= 1, "
            f"got free_thresh {free}, occupied_thresh {occupied}"
        )
    mode = raw.get("mode", "trinary")
    if mode not in MODES:
        raise RosMapError(f"{source}: 'mode' must be one of {', '.join(MODES)}, got {mode!r}")
    path = Path(image.strip())
    if base_dir is not None and not path.is_absolute():
        path = base_dir / path
    return RosMapMeta(
        path, resolution, _origin(raw, source), _negate(raw, source), occupied, free, str(mode)
    )


def read_map_yaml(path: str | Path) -> RosMapMeta:
    """Read a ``map.yaml``; the image path is resolved against the yaml's folder."""
    p = Path(path)
    return parse_map_yaml(read_text(p, "map yaml", RosMapError), str(p), p.parent)


def _pgm_tokens(data: bytes, count: int, source: str) -> tuple[list[bytes], int]:
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < count:
        while pos < len(data) and data[pos : pos + 1].isspace():
            pos += 1
        if data[pos : pos + 1] == b"#":
            while pos < len(data) and data[pos] not in b"\r\n":
                pos += 1
            continue
        start = pos
        while pos < len(data) and not data[pos : pos + 1].isspace():
            pos += 1
        if start == pos:
            raise RosMapError(f"{source}: PGM header is truncated")
        tokens.append(data[start:pos])
    return tokens, pos + 1  # one whitespace byte ends the header


def parse_pgm(data: bytes, source: str = "<pgm>") -> FloatArray:
    """Decode a binary (``P5``) or plain (``P2``) PGM image.

    Args:
        data: The file's bytes.
        source: Name used in error messages.

    Returns:
        ``(H, W)`` float grey values scaled to 0-255, first row = the image's top row.

    Raises:
        RosMapError: on a bad header or too little pixel data.
    """
    tokens, pos = _pgm_tokens(data, 4, source)
    magic = tokens[0]
    if magic not in (b"P2", b"P5"):
        raise RosMapError(f"{source}: not a PGM image (magic {magic!r}, expected P2 or P5)")
    try:
        width, height, maxval = (int(t) for t in tokens[1:])
    except ValueError:
        raise RosMapError(f"{source}: PGM header has a non-integer size or maxval") from None
    if width < 1 or height < 1 or not 1 <= maxval <= 65535:
        raise RosMapError(f"{source}: PGM size {width}x{height} or maxval {maxval} is invalid")
    n = width * height
    if magic == b"P5":
        dtype = np.dtype(np.uint8) if maxval < 256 else np.dtype(">u2")
        if len(data) - pos < n * dtype.itemsize:
            raise RosMapError(f"{source}: PGM pixel data is truncated")
        values = np.frombuffer(data, dtype=dtype, count=n, offset=pos).astype(np.float64)
    else:
        body = b" ".join(line.split(b"#")[0] for line in data[pos:].splitlines())
        try:
            values = np.array([int(t) for t in body.split()[:n]], dtype=np.float64)
        except ValueError:
            raise RosMapError(f"{source}: PGM pixel data is not integers") from None
        if values.size < n:
            raise RosMapError(f"{source}: PGM pixel data is truncated")
    return values.reshape(height, width) * (255.0 / maxval)


def _read_with_pillow(path: Path) -> FloatArray:
    try:
        with Image.open(path) as opened:
            opened.load()
            if opened.mode.startswith("I;16"):
                wide: FloatArray = np.asarray(opened, dtype=np.float64) / 257.0
                return wide
            img: Image.Image = opened
            if img.mode not in ("L", "LA", "RGB", "RGBA"):
                has_alpha = "A" in img.mode or "transparency" in img.info
                img = img.convert("RGBA" if has_alpha else "RGB")
            arr: FloatArray = np.asarray(img, dtype=np.float64)
            mode = img.mode
    except (OSError, UnidentifiedImageError, ValueError) as exc:
        raise RosMapError(f"{path}: cannot read map image: {exc}") from None
    if arr.ndim == 2:
        return arr
    colour = arr.shape[2] - 1 if mode.endswith("A") else arr.shape[2]
    gray: FloatArray = arr[..., :colour].mean(axis=2)
    return gray


def read_map_image(path: str | Path) -> FloatArray:
    """Read an occupancy image as grey values.

    Args:
        path: A PGM (``P2``/``P5``, decoded here) or any image Pillow reads (PNG, ...).

    Returns:
        ``(H, W)`` float grey values 0-255, first row = the image's top (northern) row.

    Raises:
        RosMapError: when the file is missing or not a readable image.
    """
    p = Path(path)
    if p.suffix.lower() != ".pgm":
        return _read_with_pillow(p)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise RosMapError(f"{p}: cannot read map image: {exc.strerror or exc}") from None
    return parse_pgm(data, str(p))


def pixel_free(gray: FloatArray, meta: RosMapMeta) -> BoolGrid:
    """Which pixels are free under ``map_server``'s thresholds.

    Args:
        gray: ``(H, W)`` grey values 0-255.
        meta: The map description (``negate``, thresholds, ``mode``).

    Returns:
        ``(H, W)`` bool, same orientation as ``gray``; occupied and unknown pixels are False.
    """
    if meta.mode == "raw":
        percent = np.rint(255.0 - gray if meta.negate else gray)
        occ = np.where(percent <= 100.0, percent / 100.0, np.nan)
    else:
        occ = gray / 255.0 if meta.negate else (255.0 - gray) / 255.0
    with np.errstate(invalid="ignore"):
        free: BoolGrid = (occ < meta.free_thresh) & ~(occ > meta.occupied_thresh)
    return free


def cell_factor(cell_size_m: float, resolution_m: float, source: str = "<map>") -> int:
    """Pixels per cell side: ``cell_size_m / resolution_m``, which must be a whole number >= 1.

    Raises:
        RosMapError: when the ratio is not a positive whole number.
    """
    if not math.isfinite(cell_size_m) or cell_size_m <= 0:
        raise RosMapError(f"{source}: cell size must be a positive number, got {cell_size_m}")
    ratio = cell_size_m / resolution_m
    k = round(ratio)
    if k < 1 or abs(ratio - k) > 1e-6 * ratio:
        raise RosMapError(
            f"{source}: cell size {cell_size_m} m is not a whole multiple of the map resolution "
            f"{resolution_m} m (ratio {ratio:g})"
        )
    return int(k)


def downsample_free(free_px: BoolGrid, factor: int, free_fraction: float) -> BoolGrid:
    """Pool free pixels into square cells.

    Args:
        free_px: ``(Hp, Wp)`` bool, ``free_px[y, x]`` with ``y = 0`` the southern-most row.
        factor: Pixels per cell side, ``k >= 1``.
        free_fraction: A cell is free when at least this share of its ``k * k`` pixels is free,
            in ``(0, 1]``.

    Returns:
        ``(Hp // k, Wp // k)`` bool; the last ``Hp % k`` rows (north) and ``Wp % k`` columns
        (east) are dropped.

    Raises:
        ValueError: when ``free_fraction`` is out of range or the map is smaller than one cell.
    """
    if not 0.0 < free_fraction <= 1.0:
        raise ValueError(f"free fraction must be in (0, 1], got {free_fraction}")
    h, w = free_px.shape[0] // factor, free_px.shape[1] // factor
    if h == 0 or w == 0:
        raise ValueError(
            f"the {free_px.shape[1]}x{free_px.shape[0]} px map is smaller than one "
            f"{factor}x{factor} px cell"
        )
    blocks = free_px[: h * factor, : w * factor].reshape(h, factor, w, factor)
    counts = blocks.sum(axis=(1, 3))
    needed = math.ceil(free_fraction * factor * factor - 1e-9)
    pooled: BoolGrid = counts >= needed
    return pooled


def read_ros_map(
    yaml_path: str | Path,
    cell_size_m: float | None = None,
    free_fraction: float = DEFAULT_FREE_FRACTION,
) -> RosGrid:
    """Read a ``map.yaml`` and its image and pool the pixels into layout cells.

    Args:
        yaml_path: The ``map.yaml``.
        cell_size_m: Side of one cell, metres; a whole multiple of the resolution (default: the
            resolution, one pixel per cell).
        free_fraction: Share of a cell's pixels that must be free, in ``(0, 1]``.

    Returns:
        The pooled grid in the map frame.

    Raises:
        RosMapError: naming the file and the problem.
    """
    meta = read_map_yaml(yaml_path)
    source = str(yaml_path)
    size = meta.resolution_m if cell_size_m is None else cell_size_m
    factor = cell_factor(size, meta.resolution_m, source)
    gray = read_map_image(meta.image)
    free_px = pixel_free(gray, meta)[::-1]
    try:
        free = downsample_free(free_px, factor, free_fraction)
    except ValueError as exc:
        raise RosMapError(f"{source}: {exc}") from None
    return RosGrid(free=free, cell_size_m=size, origin_m=meta.origin_m)
