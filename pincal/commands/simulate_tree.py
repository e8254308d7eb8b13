"""``simulate`` of a tree: the command line's values made into a
:class:`pincal.simulate.tree.TreeSimulation` (a known tree's preset where the flags leave it
open: its targets, the frame carrying its camera, its home, its spans), the captures rendered,
and the lines that say what was written and how to fit it.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from ..errors import InputError
from ..inputs.robots import tree_preset, urdf_path
from ..outputs.folder import check_writable
from ..simulate.tree import TreeSimulation, simulate_tree
from ..vision.render import Look


def pairs(text: str, flag: str) -> list[tuple[str, str]]:
    """'A=B,C=D' as [(A, B), (C, D)]; else bad input naming the flag."""
    out = []
    for item in text.split(","):
        name, eq, value = item.partition("=")
        if not eq or not name.strip() or not value.strip():
            raise InputError(f"{flag} takes NAME=VALUE,..., not '{text}'", culprit=flag)
        out.append((name.strip(), value.strip()))
    return out


def simulate_tree_command(urdf, out, *, targets: str | None = None,
                          sensor_frame: str | None = None, home: str | None = None,
                          seed: int = 0, random: int = 0, heldout: int = 20,
                          camera_distance: float | None = None, noise: float = 2.0,
                          compliance: float = 0.0, lateral: float = 0.0, poses=None,
                          observations: str = "images", markers: int = 1,
                          image_scale: float = 1.0, sessions: int = 1, bag=None,
                          harmonic: float = 0.0) -> list[str]:
    """OUT/ of a tree's simulation from the command line's values (``targets`` and ``home`` as
    the flags' NAME=VALUE text, ``sensor_frame`` a frame or 'world'); returns the lines that say
    what was written and how to fit it."""
    preset = tree_preset(urdf)
    if bag or harmonic:
        raise InputError("simulate of a tree renders images, a tracker's points or a pose "
                         "sensor's poses (no --bag or --harmonic)", culprit="--targets")
    chosen = tuple(pairs(targets, "--targets")) if targets else preset.targets
    if sensor_frame:
        sensor = None if sensor_frame == "world" else sensor_frame
    else:
        sensor = preset.sensor_frame if preset is not None and not targets else None
    if home:
        try:
            at = {k: float(v) for k, v in pairs(home, "--home")}
        except ValueError:
            raise InputError(f"--home takes JOINT=VALUE,... [rad] on a tree, not '{home}'",
                             culprit="--home") from None
    else:
        at = dict(preset.home) if preset is not None else None
    extra, distance = {}, 0.9
    if preset is not None and not targets:
        extra = {"random_range_deg": preset.random_range_deg, "spans_deg": preset.spans_deg}
        distance = preset.camera_distance
    sim = TreeSimulation(targets=chosen, sensor_frame=sensor, seed=seed,
                         n_random=random or 50, n_heldout=heldout, home=at,
                         camera_distance=distance if camera_distance is None
                         else camera_distance, look=Look(noise_sigma=noise),
                         compliance=compliance, lateral=lateral, extra_poses=poses,
                         observations=observations, markers=markers,
                         image_scale=image_scale, **extra)
    on = ", ".join(f"{n} on {f}" for n, f in chosen)
    if sessions > 1:
        root = Path(out)
        check_writable(root)
        for k in range(sessions):
            simulate_tree(urdf_path(urdf), root / f"s{k + 1}", replace(sim, session=k))
        return [f"simulated {urdf} as a tree (seed {seed}) into {root}: {sessions} sessions of "
                "the same robot, the camera and the boards moved between them "
                f"(s1 .. s{sessions}, each with captures/, heldout/ and truth/)",
                f"fit them together: pincal fit {urdf} "
                + " ".join(str(root / f"s{k + 1}" / "captures") for k in range(sessions))
                + " -o OUT/"]
    s = simulate_tree(urdf_path(urdf), out, sim)
    if observations != "images":
        f = f"{observations}.csv"
        by = (f"a tracker (seed {seed}; {s['markers']} markers" if observations == "points"
              else f"a pose sensor (seed {seed}")
        return [f"simulated {urdf} as a tree seen by {by}; targets {on}) into {s['out']}:",
                f"  captures/  {f} of {s['captures']} poses ({s['all_targets']} show every "
                f"target; {s['joints']} moving joints)",
                f"  heldout/   {f} of {s['heldout']} poses",
                "  truth/     truth.urdf, truth.json"]
    where = f"carried by '{sensor}'" if sensor else "fixed in front"
    return [f"simulated {urdf} as a tree (seed {seed}; targets {on}; the camera {where}) into "
            f"{s['out']}:",
            f"  captures/  {s['captures']} robot images ({s['all_targets']} show every board; "
            f"{s['joints']} moving joints), {s['intrinsics']} intrinsics images",
            f"  heldout/   {s['heldout']} images (K and dist given)",
            "  truth/     truth.urdf, truth.json"]
