"""Everything that speaks OpenCV: board detection, PnP, intrinsics, and image rendering.

No other pincal module imports ``cv2``. Functions here take and return numpy arrays and the small
dataclasses of :mod:`pincal.board` and :mod:`pincal.camera`.
"""
