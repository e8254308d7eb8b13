"""capture.yaml's ``tolerances``: the 1-sigma widths of the kinematic prior, read and
validated (what they mean, their defaults and where those come from:
:mod:`pincal.identify.tolerances`)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import InputError

KINDS = ("translation_mm", "rotation_mrad", "offset_mrad")
DEFAULTS = {"translation_mm": 2.0, "rotation_mrad": 3.0, "offset_mrad": 10.0}
YAML_KEYS = (*KINDS, "joints", "parameters")


@dataclass(frozen=True)
class Tolerances:
    """1-sigma widths of the kinematic prior (module docstring)."""

    translation_mm: float = DEFAULTS["translation_mm"]
    rotation_mrad: float = DEFAULTS["rotation_mrad"]
    offset_mrad: float = DEFAULTS["offset_mrad"]
    joints: dict = field(default_factory=dict)
    """{joint name: {kind: width}}."""
    parameters: dict = field(default_factory=dict)
    """{parameter name: width in its report unit}."""

    @classmethod
    def parse(cls, data, where: str) -> Tolerances:
        """From capture.yaml's ``tolerances`` mapping (None: the defaults); bad input naming
        the key for anything else than positive numbers under the documented keys."""
        if data is None:
            return cls()
        if not isinstance(data, dict):
            raise InputError(f"{where}: tolerances must be a mapping of {', '.join(YAML_KEYS)}",
                             culprit="tolerances")
        for k in data:
            if k not in YAML_KEYS:
                raise InputError(f"{where}: tolerances.{k} is not a tolerance; the keys are "
                                 f"{', '.join(YAML_KEYS)}", culprit=f"tolerances.{k}")
        kinds = {k: _width(data[k], where, f"tolerances.{k}") for k in KINDS if k in data}
        joints = {}
        for nm, d in (data.get("joints") or {}).items():
            if not isinstance(d, dict) or any(k not in KINDS for k in d):
                raise InputError(f"{where}: tolerances.joints.{nm} takes "
                                 f"{', '.join(KINDS)}", culprit=f"tolerances.joints.{nm}")
            joints[str(nm)] = {k: _width(v, where, f"tolerances.joints.{nm}.{k}")
                               for k, v in d.items()}
        params = {str(nm): _width(v, where, f"tolerances.parameters.{nm}")
                  for nm, v in (data.get("parameters") or {}).items()}
        return cls(**kinds, joints=joints, parameters=params)

    def to_dict(self) -> dict:
        return {"translation_mm": self.translation_mm, "rotation_mrad": self.rotation_mrad,
                "offset_mrad": self.offset_mrad, "joints": dict(self.joints),
                "parameters": dict(self.parameters)}

    def with_command_line(self, mm: float | None, mrad: float | None) -> Tolerances:
        """``--tolerance-mm`` / ``--tolerance-mrad`` over these (None: not given)."""
        out = self
        if mm is not None:
            out = replace(out, translation_mm=_width(mm, "--tolerance-mm", "--tolerance-mm"))
        if mrad is not None:
            w = _width(mrad, "--tolerance-mrad", "--tolerance-mrad")
            out = replace(out, rotation_mrad=w, offset_mrad=max(w, out.offset_mrad))
        return out


def _width(v, where: str, key: str) -> float:
    try:
        w = float(v)
    except (TypeError, ValueError):
        w = float("nan")
    if not np.isfinite(w) or w <= 0:
        raise InputError(f"{where}: {key} must be a positive number, not {v!r}", culprit=key)
    return w
