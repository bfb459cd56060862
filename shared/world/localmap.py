"""Egocentric, heading-up local occupancy map cut from the agent's map (PseudoSLAM-style observation).

Values: 0 free, 1 unknown, 2 obstacle. The robot faces up (row 0); its left is column 0. With
``anchor="centre"`` it sits at the middle of the window, with ``"bottom"`` at the bottom middle.
"""

from __future__ import annotations

import math
from collections import deque

import cv2
import numpy as np

from shared.world.config import LocalMapConfig
from shared.world.maps import UNKNOWN


def egocentric_affine(pose: np.ndarray, map_res: float, pad: int, cfg: LocalMapConfig) -> np.ndarray:
    """2x3 affine from local-map pixels (u right, v down) to padded agent-map pixels (cv2 convention)."""
    x, y, th = (float(v) for v in pose)
    rl = cfg.resolution or map_res
    k = rl / map_res
    n = cfg.size
    cu = (n - 1) / 2
    cv = (n - 1) / 2 if cfg.anchor == "centre" else n - 0.5
    c, s = math.cos(th), math.sin(th)
    # map point = pose + f * heading + r * right, f = (cv - v) * rl, r = (u - cu) * rl, right = (-s, c)
    x0 = x / map_res - 0.5 + pad
    y0 = y / map_res - 0.5 + pad
    return np.array([
        [-k * s, -k * c, x0 + k * (cv * c + cu * s)],
        [k * c, -k * s, y0 + k * (cv * s - cu * c)],
    ])


def egocentric(code_padded: np.ndarray, pose: np.ndarray, map_res: float, pad: int,
               cfg: LocalMapConfig) -> np.ndarray:
    """uint8 [size, size] window of ``code_padded`` around ``pose`` (map-frame metres)."""
    m = egocentric_affine(pose, map_res, pad, cfg)
    return cv2.warpAffine(code_padded, m, (cfg.size, cfg.size),
                          flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=UNKNOWN)


class FrameStack:
    """The last ``stack`` local maps, oldest first; reset fills it with copies of the first frame."""

    def __init__(self, stack: int):
        self.frames: deque[np.ndarray] = deque(maxlen=stack)

    def reset(self, frame: np.ndarray) -> np.ndarray:
        self.frames.clear()
        for _ in range(self.frames.maxlen or 1):
            self.frames.append(frame)
        return self.array()

    def push(self, frame: np.ndarray) -> np.ndarray:
        self.frames.append(frame)
        return self.array()

    def array(self) -> np.ndarray:
        if len(self.frames) == 1:
            return self.frames[0][None]  # a view: the frame is a fresh array every step anyway
        return np.stack(self.frames)
