import numpy as np
import pytest

from pincal.model import KinematicModel
from pincal.robots import robot

ARMS = ("offset7", "panda", "ur5")


@pytest.fixture(params=ARMS)
def arm(request):
    spec = robot(request.param)
    return spec, KinematicModel.from_urdf(spec.urdf, spec.tool_frame)


def assert_close(actual, expected, atol, rtol=0.0, what=""):
    """Like np.testing.assert_allclose, but also fails on NaN anywhere in actual."""
    actual = np.asarray(actual, float)
    assert np.all(np.isfinite(actual)), f"{what}: non-finite values"
    np.testing.assert_allclose(actual, expected, atol=atol, rtol=rtol, err_msg=what)
