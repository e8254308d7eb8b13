"""An image made small for a page (the live page of ``pincal watch``).

The image (or a box of it: the board and a margin about it) is read as grey, scaled by
``width / w`` with area averaging (OpenCV's INTER_AREA, which does not alias a board's fine
squares), and written as a JPEG.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

JPEG_QUALITY = 80


def write_thumbnail(image: Path, out: Path, width: int = 480,
                    box: tuple[float, float, float, float] | None = None
                    ) -> tuple[int, int, float, int, int] | None:
    """OUT (a JPEG at most ``width`` px wide) of IMAGE, or of the part of it in ``box`` (u0,
    v0, u1, v1) [px], cut to the image; returns (width, height, scale, u0, v0): the
    thumbnail's size [px], thumbnail px per image px, and the image pixel at the thumbnail's
    top left corner, or None when the image does not decode. A point (u, v) of the image is at
    ((u - u0 + 0.5) s - 0.5, (v - v0 + 0.5) s - 0.5) in the thumbnail. Written under a
    temporary name and renamed, so that a page reading it never sees half a file."""
    gray = cv2.imread(str(image), cv2.IMREAD_GRAYSCALE)
    if gray is None:
        return None
    h, w = gray.shape
    u0, v0 = 0, 0
    if box is not None:
        u0, v0 = max(0, int(box[0])), max(0, int(box[1]))
        u1, v1 = min(w, int(np.ceil(box[2])) + 1), min(h, int(np.ceil(box[3])) + 1)
        if u1 > u0 + 1 and v1 > v0 + 1:
            gray = gray[v0:v1, u0:u1]
        else:
            u0, v0 = 0, 0
    hh, ww = gray.shape
    s = min(1.0, width / ww)
    small = cv2.resize(gray, (max(1, round(ww * s)), max(1, round(hh * s))),
                       interpolation=cv2.INTER_AREA) if s < 1.0 else gray
    tmp = Path(out).with_name(Path(out).name + ".part.jpg")
    cv2.imwrite(str(tmp), small, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    os.replace(tmp, out)
    return small.shape[1], small.shape[0], small.shape[1] / ww, u0, v0
