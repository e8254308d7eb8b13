"""pincal: kinematic calibration of a serial arm from images of a board seen by one camera.

Stable public names (docs/spec.md section 3): :func:`fit_circle`, :func:`dh_from_axes`,
:func:`compensate` (the joint commands that reach targets under a calibration's non-geometric
terms). They are imported on first use, so that ``python -m pincal --help`` does not load SciPy.
"""

from .errors import InputError, PincalError
from .version import __version__

__all__ = ["compensate", "dh_from_axes", "fit_circle", "InputError", "PincalError", "__version__"]


def __getattr__(name: str):
    if name == "fit_circle":
        from .identify.rough import fit_circle

        return fit_circle
    if name == "compensate":
        from .outputs.compensation import compensate

        return compensate
    if name == "dh_from_axes":
        from .model.dh import dh_from_axes

        return dh_from_axes
    raise AttributeError(f"module 'pincal' has no attribute '{name}'")
