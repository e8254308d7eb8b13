"""Everything that speaks OpenCV: board detection, PnP, intrinsics, and image rendering.

No other pincal module imports ``cv2``. Functions here take and return numpy arrays and the small
dataclasses of :mod:`pincal.board` and :mod:`pincal.model.camera`.
"""

import cv2 as _cv2

# pincal's parallelism is one image per process. OpenCV's own thread pool is never started, so
# that forking worker processes is safe (a pool inherited across fork deadlocks the child).
_cv2.setNumThreads(1)
