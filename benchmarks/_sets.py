"""Simulated capture sets shared by the benchmarks (cached under a folder, by their options)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from pincal.inputs.robots import robot
from pincal.simulate.rig import SimulationOptions, simulate


def simulated(root: Path, name: str, seed: int = 1, **kw) -> Path:
    """OUT folder of `simulate` for the arm `name` with these options (rendered once)."""
    spec = robot(name)
    opts = SimulationOptions(seed=seed, tool_frame=spec.tool_frame, **kw)
    ident = dict(kw)
    if ident.get("extra_poses"):  # by content: plan writes into temporary folders
        ident["extra_poses"] = hashlib.sha1(Path(ident["extra_poses"]).read_bytes()).hexdigest()
    key = hashlib.sha1(json.dumps([name, seed, sorted(ident.items())], default=str).encode())
    out = root / f"{name}-{key.hexdigest()[:10]}"
    if not (out / "truth" / "truth.json").exists():
        simulate(spec.urdf, out, opts)
    return out
