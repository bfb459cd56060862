"""Loaders for HouseExpo JSON plans and occupancy images. Errors name the file and the problem.

HouseExpo: ``verts`` is one closed outline polygon in metres whose thin slits are the interior walls;
``room_category`` maps a room type to bounding boxes [x0, y0, x1, y1] in metres. Images: 8-bit grey,
255 = free floor, 0 = wall or outside, at a scale the caller gives (m/px).
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from shared.world.floorplan import FloorPlan, PlanError

_SHIFT = 4  # cv2 fixed-point bits: polygons are drawn with 1/16-pixel precision


def load_houseexpo(path: str | Path, resolution: float = 0.05, margin_px: int = 2) -> FloorPlan:
    """Rasterises a HouseExpo JSON plan: fill the outline, then draw it as 1-px (8-connected) walls.

    Drawing the outline keeps slits narrower than a pixel as walls instead of letting the fill close them.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise PlanError(f"{path}: cannot read file: {exc.strerror or exc}") from exc
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PlanError(f"{path}: invalid JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise PlanError(f"{path}: the top level must be an object")
    if "verts" not in data:
        raise PlanError(f"{path}: missing field 'verts'")
    try:
        verts = np.asarray(data["verts"], dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise PlanError(f"{path}: field 'verts' is not a list of [x, y] numbers") from exc
    if verts.ndim != 2 or verts.shape[1] != 2 or len(verts) < 3 or not np.isfinite(verts).all():
        raise PlanError(f"{path}: field 'verts' must hold at least 3 finite [x, y] points, got {verts.shape}")
    lo = verts.min(0)
    size = np.ceil((verts.max(0) - lo) / resolution).astype(int) + 2 * margin_px + 1
    if size.max() > 20000:
        raise PlanError(f"{path}: plan of {size[0]}x{size[1]} px at {resolution} m/px is too large")
    origin = lo - margin_px * resolution
    # Pixel (r, c) covers [c, c+1) x [r, r+1) in pixel units, so its centre sits at c + 0.5.
    pts = np.round(((verts - origin) / resolution - 0.5) * (1 << _SHIFT)).astype(np.int32)[None]
    img = np.zeros((size[1], size[0]), np.uint8)
    cv2.fillPoly(img, pts, 255, lineType=cv2.LINE_8, shift=_SHIFT)
    cv2.polylines(img, pts, True, 0, thickness=1, lineType=cv2.LINE_8, shift=_SHIFT)
    free = img > 0
    if not free.any():
        raise PlanError(f"{path}: the outline encloses no free space at {resolution} m/px")
    rooms = _rooms_from_boxes(data.get("room_category"), free, origin, resolution, path)
    return FloorPlan(free=free, resolution=resolution, name=path.name, rooms=rooms)


def _rooms_from_boxes(cats, free, origin, res, path) -> np.ndarray | None:
    """Each free pixel takes the smallest room box that holds it (HouseExpo boxes overlap)."""
    if cats is None:
        return None
    if not isinstance(cats, dict):
        raise PlanError(f"{path}: field 'room_category' must be an object of type -> boxes")
    boxes = []
    for kind, items in cats.items():
        try:
            arr = np.asarray(items, dtype=np.float64).reshape(-1, 4)
        except (TypeError, ValueError) as exc:
            raise PlanError(f"{path}: room_category '{kind}' must be a list of [x0, y0, x1, y1]") from exc
        boxes.extend(arr)
    rooms = np.full(free.shape, -1, np.int16)
    best = np.full(free.shape, np.inf)
    for k, (x0, y0, x1, y1) in enumerate(boxes):
        c0, r0 = np.floor((np.array([x0, y0]) - origin) / res).astype(int)
        c1, r1 = np.ceil((np.array([x1, y1]) - origin) / res).astype(int)
        r0, c0 = max(r0, 0), max(c0, 0)
        area = abs((x1 - x0) * (y1 - y0))
        sub = best[r0:r1, c0:c1]
        take = sub > area
        sub[take] = area
        rooms[r0:r1, c0:c1][take] = k
    rooms[~free] = -1
    # Free space outside every box (corridors, halls) becomes rooms of its own, one per component.
    rest = free & (rooms < 0)
    if rest.any():
        n, labels = cv2.connectedComponents(rest.astype(np.uint8), connectivity=4)
        rooms[rest] = (len(boxes) - 1 + labels[rest]).astype(np.int16)
    return rooms


def load_image(path: str | Path, resolution: float) -> FloorPlan:
    """An occupancy image (>= 128 free). Rooms: free space split at door-sized necks (see rooms_from_free)."""
    path = Path(path)
    if not path.is_file():
        raise PlanError(f"{path}: no such image file")
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise PlanError(f"{path}: unreadable image (not a PNG/JPEG/BMP that OpenCV can decode)")
    free = img >= 128
    if not free.any():
        raise PlanError(f"{path}: the image has no free (white) pixels")
    rooms = rooms_from_free(free, resolution)
    return FloorPlan(free=free, resolution=resolution, name=path.name, rooms=rooms)


def rooms_from_free(free: np.ndarray, resolution: float, door_m: float = 1.0) -> np.ndarray:
    """Room ids: cores = free space eroded by half a door width; every free pixel joins its nearest core."""
    k = max(1, int(round(door_m / 2 / resolution)))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1))
    cores = cv2.erode(free.astype(np.uint8), kernel, borderValue=0)
    if not cores.any():
        _, labels = cv2.connectedComponents(free.astype(np.uint8), connectivity=4)
        rooms = labels.astype(np.int16) - 1
        rooms[~free] = -1
        return rooms
    # DIST_LABEL_CCOMP labels every pixel with the connected component of its nearest zero pixel.
    _, labels = cv2.distanceTransformWithLabels(
        (1 - cores).astype(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_CCOMP
    )
    rooms = labels.astype(np.int16) - 1
    rooms[~free] = -1
    return rooms
