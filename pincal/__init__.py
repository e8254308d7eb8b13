"""pincal: kinematic calibration of a serial arm from images of a board seen by one camera.

Stable public names (docs/spec.md section 3): :func:`fit_circle`, :func:`dh_from_axes`.
"""

from .dh import dh_from_axes
from .errors import InputError, PincalError
from .rough import fit_circle
from .version import __version__

__all__ = ["dh_from_axes", "fit_circle", "InputError", "PincalError", "__version__"]
