"""What the data cannot tell, in a robot's words (report.json ``identifiability.cannot_tell``).

The identifiability analysis names, per fixed parameter, the kept ones it merges into. Read
the other way round, a kept parameter stands for every fixed one merging into it first: the
data measure their sum. Two readings are added for the kinematic families where that matters
most:

* all joint axes parallel (a SCARA's, at home, within :data:`PARALLEL_TOL`): the tool only
  turns about that direction, so no pose shows where along it the sensor sits: the slides of
  the joints along it and the target's offset along it merge into the sensor's offset along
  it, which is held at its start value; the images measure the sensor-to-target distance
  along the axis;
* prismatic joints: their zero along their travel (their slide) merges into the placements.
"""

from __future__ import annotations

import numpy as np

PARALLEL_TOL = 1e-2
"""[rad] Joint axes within this angle at home count as one common direction."""


def _direction_name(u: np.ndarray) -> str:
    k = int(np.argmax(np.abs(u)))
    if abs(u[k]) > np.cos(np.radians(5.0)):
        return f"the root frame's {'-' if u[k] < 0 else ''}{'xyz'[k]}"
    return f"({u[0]:.2f}, {u[1]:.2f}, {u[2]:.2f}) in the root frame"


def common_axis(kin, home: np.ndarray) -> np.ndarray | None:
    """The direction (3,) all chain joints' axes share at ``home`` (root frame, the first
    joint's sense), or None when they do not (or there is one joint)."""
    if kin.n < 2:
        return None
    _, dirs = kin.joint_axes(np.asarray(home, float))
    u = dirs[0] / np.linalg.norm(dirs[0])
    if all(abs(float(d @ u)) / np.linalg.norm(d) > np.cos(PARALLEL_TOL) for d in dirs[1:]):
        return u
    return None


SPELLED_OUT = 6
"""A list of parameters up to this long is spelled out in the summary; a longer one is grouped
(:func:`grouped`), and report.json keeps every name."""


def grouped(names: list[str]) -> str:
    """Parameter names ``BLOCK.LABEL`` in a line a person reads at a glance: by kind (a joint's
    origin, a placement, the intrinsics, a non-geometric term), then by joint or block, with
    counts, e.g. ``"joint origins: 14 (l_shoulder 6, l_elbow 5, l_wrist 3); tool_T_board 2
    (tx, ty)"``. The order is the names' own (the chain's, root first)."""
    from ...model.parameters import TWIST_LABELS
    from ...model.terms import BLOCKS

    kinds: dict = {}
    for name in names:
        block, _, label = name.partition(".")
        base = block.split("@", 1)[0]
        if base in BLOCKS:
            kind, key = f"{base} terms", label.rsplit("_", 1)[0] if "_" in label else label
        elif base in ("intrinsics", "tool_points") or "_T_" in base:
            kind, key = block, None
        elif label in TWIST_LABELS:
            kind, key = "joint origins", block
        else:
            kind, key = block, None
        kinds.setdefault(kind, {}).setdefault(key, []).append(label)
    parts = []
    for kind, by_key in kinds.items():
        n = sum(len(v) for v in by_key.values())
        if list(by_key) == [None]:
            labels = by_key[None]
            parts.append(f"{kind} {n} ({', '.join(labels[:SPELLED_OUT])}"
                         f"{', ...' if len(labels) > SPELLED_OUT else ''})")
            continue
        items = sorted(by_key.items(), key=lambda kv: -len(kv[1])) if len(by_key) > 4 \
            else list(by_key.items())
        shown = ", ".join(f"{k} {len(v)}" for k, v in items[:4])
        more = f", {len(items) - 4} more joints" if len(items) > 4 else ""
        parts.append(f"{kind}: {n} over {len(by_key)} joint{'s' if len(by_key) > 1 else ''} "
                     f"({shown}{more})")
    return "; ".join(parts)


def cannot_tell(kin, identifiability, sensor: str, target: str, home,
                data: str = "the images", unit: str = "px") -> list[dict]:
    """[{kind, parameters, into, text}]: 'common_axis' (all axes parallel), then 'merge' per
    kept parameter that stands for two or more fixed ones, then 'weak' for those seen too
    weakly (one entry; ``unit``: the residuals', px or x the stated noise)."""
    merges = identifiability.merges
    expl = identifiability.explanations
    out = []
    u = common_axis(kin, home)
    if u is not None:
        slides = [n for n, why in expl.items() if n in merges and "along its axis" in why]
        into = sorted({merges[n][0] for n in slides})
        where = _direction_name(u)
        text = (f"all {kin.n} joint axes are parallel (along {where}): the tool only turns "
                f"about that direction, so {data} do not show where along it {sensor} sits "
                "relative to the robot's base")
        if slides:
            text += (f": the joints' slides along it ({', '.join(slides)}) merge into "
                     f"{' and '.join(into)}, which carries their sum, and each is "
                     + ("bounded only by its tolerance" if _bounded(expl, slides)
                        else "held at its start value"))
        text += (f". What {data} measure is the distance from the sensor to the {target} "
                 "along the axis, not the robot's height under the sensor")
        out.append({"kind": "common_axis", "parameters": slides, "into": into,
                    "direction": u.tolist(), "text": text})
    groups: dict = {}
    for name, kept in merges.items():
        groups.setdefault(kept[0], []).append(name)
    for kept, names in sorted(groups.items(), key=lambda kv: -len(kv[1])):
        if len(names) < 2:
            continue
        tail = (f"as well: {data} cannot tell them apart, so " +
                ("they are bounded only by their tolerances" if _bounded(expl, names)
                 else "they are held at their start values")
                + f" and {kept} carries their sum")
        entry = {"kind": "merge", "parameters": names, "into": [kept],
                 "text": f"{kept} stands for {', '.join(names)} {tail}"}
        if len(names) > SPELLED_OUT:
            entry["summary"] = (f"{kept} stands for {len(names)} parameters "
                                f"({grouped(names)}) {tail}")
        out.append(entry)
    weak = list(identifiability.weak)
    if weak:
        noise = identifiability.noise
        at = f" at a residual noise of {noise:.2g} {unit}" if noise is not None else ""
        tail = (f"seen too weakly by {data}{at} to be worth estimating: "
                + ("estimated within their tolerances" if _bounded(expl, weak)
                   else "held at the start value")
                + " (report.json's identifiability.fixed gives each one's predicted std)")
        entry = {"kind": "weak", "parameters": weak, "into": [],
                 "text": f"{', '.join(weak)} {'is' if len(weak) == 1 else 'are'} {tail}"}
        if len(weak) > SPELLED_OUT:
            entry["summary"] = f"{len(weak)} parameters are {tail}: {grouped(weak)}"
        out.append(entry)
    return out


def _bounded(expl: dict, names) -> bool:
    """Whether these unseen parameters were estimated with their tolerance prior (their
    sentences say so) rather than held."""
    return any("bounded only by its tolerance" in (expl.get(n) or "") for n in names)
