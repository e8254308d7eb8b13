"""The calibrated rig as one record: what ``fit`` writes (report.json) and every later command
(check, evaluate, plan, predict, correct, watch) reads back once.

A :class:`Calibration` holds the kinematics (the joint corrections on the nominal chain, and
the non-geometric terms), the sensor and target placements of every session, the intrinsics,
the marker table (points), the parameters with their covariance over the identifiable set, the
directions the data could not see, and the calibration's own residual. Writers
(:mod:`pincal.outputs.report.build`) serialise it; readers get it from :meth:`Calibration.load`
and ask it for what they need: the chain for the URDF they were given (nominal or calibrated:
:meth:`Calibration.chain`), the chain models of the calibration, its geometric part and its
classic model (:meth:`Calibration.models`), or the fit's own model with its covariance
(:meth:`Calibration.fit_model`, for predictions).

Joint corrections are twists on the right of the nominal joint placement
(``parent_M_j = nominal · exp(x_j)``); on calibrated.urdf, what is left beyond the corrections
it holds: M_cal exp(c) = M_nom exp(x), c = log(exp(-held) exp(x)).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from .camera import Intrinsics
from .chain import KinematicModel, exp6, jexp6, log6
from .parameters import TWIST_LABELS, ParameterMap
from .placement import Mount, Target, Tree
from .predict import chain_model

ORIGIN_TOL = 1e-7
"""[m, rad-ish] How close a URDF joint placement must be to the report's nominal or calibrated
one to count as the same (the corrected URDF reproduces the calibration to 1e-9)."""

CHECK_RATIO = 1.5
"""New rows fit the calibration when their RMS residual is at most this times its own."""


def load_report(path: str | Path) -> dict:
    """A report.json written by fit, as a dict; anything else is bad input naming the file."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such calibration report", culprit=str(path))
    try:
        rep = json.loads(path.read_text())
        for key in ("parameters", "tool_frame"):
            rep[key]
        tree = tree_of(rep)
        (tree or Mount(rep.get("mount", "eye-to-hand"))).from_report(rep, path)
    except (ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{path}: not a pincal report.json ({exc})", culprit=str(path)) from None
    return rep


def tree_of(rep: dict) -> Tree | None:
    """The tree of a report.json of a tree (``mount: tree``: its ``targets`` and
    ``sensor_frame``), else None."""
    if rep.get("mount") != "tree":
        return None
    return Tree(tuple(Target(t["name"], t["frame"]) for t in rep["targets"]),
                rep.get("sensor_frame"))


def _board(b: dict):
    """A report's board (``BoardSpec.to_dict``) as a :class:`pincal.board.BoardSpec`."""
    from ..board import BoardSpec

    if b["type"] == "chessboard":
        cols, rows = b["inner_corners"]
        return BoardSpec("chessboard", int(cols), int(rows), float(b["square_size"]))
    cols, rows = b["squares"]
    return BoardSpec("charuco", int(cols) - 1, int(rows) - 1, float(b["square_size"]),
                     float(b["marker_size"]), b["dictionary"], int(b.get("first_id", 0)))


def _relative(have: np.ndarray, want: np.ndarray) -> np.ndarray:
    """Per joint, the correction c with exp(have) exp(c) = exp(want) (n, 6)."""
    return np.array([log6(np.linalg.inv(exp6(h)) @ exp6(w)) for h, w in zip(have, want,
                                                                              strict=True)])


@dataclass(frozen=True)
class Chain:
    """The calibration on the chain of the URDF a command was given."""

    kin: KinematicModel
    """That URDF's chain (nominal, or calibrated.urdf's)."""
    urdf: str
    """'nominal' or 'calibrated': which of the calibration's URDFs it is."""
    corrections: np.ndarray
    """The calibration's joint corrections on it (n, 6): the full model's (with terms)."""
    geometric: np.ndarray
    """calibrated.urdf's joint corrections on it (n, 6): the geometric fit's."""
    classic: np.ndarray
    """The classic model's on it (the nominal chain): zero on the nominal URDF."""

    @property
    def calibrated(self) -> KinematicModel:
        """The calibrated chain (the full model's geometry)."""
        return self.kin.with_corrections(self.corrections)


@dataclass(frozen=True)
class Calibration:
    """A calibration as fit wrote it (module docstring); :meth:`load` reads it."""

    report: dict
    """report.json as read (what the writers put there)."""
    where: str = "the calibration"
    """Where it was read from, for messages."""
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    # ------------------------------------------------------------ reading
    @classmethod
    def load(cls, path: str | Path) -> Calibration:
        return cls(load_report(path), str(path))

    @classmethod
    def of(cls, report: dict | str | Path, where: str | None = None) -> Calibration:
        """From report.json's dict (or its path)."""
        if isinstance(report, Calibration):
            return report
        if isinstance(report, dict):
            return cls(report, where or "the calibration")
        return cls.load(report)

    @property
    def kind(self) -> str:
        """'images', 'poses' or 'points'."""
        return self.report.get("observations", "images")

    @property
    def mount_name(self) -> str:
        """'eye-to-hand', 'eye-in-hand' or 'tree'."""
        return self.report.get("mount", "eye-to-hand")

    @property
    def tree(self) -> Tree | None:
        """The rig's tree (several targets, a sensor maybe carried), or None."""
        return tree_of(self.report)

    @property
    def mount(self) -> Mount:
        """The mount; a tree's is that of its sensor (carried: eye-in-hand)."""
        tree = self.tree
        if tree is not None:
            return Mount("eye-in-hand" if tree.carried else "eye-to-hand")
        return Mount(self.mount_name)

    @property
    def placement(self):
        """What reads and names the placements: the tree or the mount."""
        return self.tree or self.mount

    @property
    def tool_frame(self) -> str:
        return self.report["tool_frame"]

    @property
    def robot(self) -> str:
        """The URDF the calibration was fitted from."""
        return self.report.get("robot", "")

    @property
    def placements(self) -> tuple[np.ndarray, np.ndarray]:
        """(sensor block, target block) 4x4 [m] of the rig as it stands now (the last
        session's)."""
        return self.placement.from_report(self.report, self.where)

    @property
    def classic_placements(self) -> tuple[np.ndarray, np.ndarray] | None:
        c = self.report.get("classic")
        return self.placement.from_report({**self.report, **c}, self.where) if c else None

    @property
    def intrinsics(self) -> Intrinsics | None:
        ir = self.report.get("intrinsics")
        return None if not ir else Intrinsics(np.array(ir["K"], float),
                                              np.array(ir["dist"], float),
                                              tuple(ir["image_size"]))

    @property
    def tool_points(self) -> dict | None:
        """{marker: (3,) [m]} in the tool frame (points), or None."""
        tp = self.report.get("tool_points")
        return None if tp is None else {m: np.array(p, float) for m, p in tp.items()}

    @property
    def board(self):
        """The board (report.json ``board``, images) as a :class:`pincal.board.BoardSpec`, or
        None."""
        b = self.report.get("board")
        if self.kind != "images" or not b:
            return None
        return _board(b)

    @property
    def boards(self):
        """The board a new image's corners are on (images): :attr:`board`, a tree's list per
        target, or None."""
        if self.tree is not None and self.kind == "images":
            return [_board(t["board"]) for t in self.report["targets"]]
        return self.board

    @property
    def board_centre(self) -> np.ndarray | None:
        """The board's centre in its own frame [m] (images), a tree's per target (T, 3), or
        None."""
        if self.tree is not None and self.kind == "images":
            return np.array([_board(t["board"]).centre() for t in self.report["targets"]])
        b = self.board
        return None if b is None else b.centre()

    @property
    def sigma(self) -> float | None:
        """The fit's residual std (px, or units of the stated noise)."""
        if self.kind == "images":
            return (self.report.get("residuals_px") or {}).get("sigma_px")
        return (self.report.get("errors") or {}).get("sigma_normalised")

    @property
    def sessions(self) -> list[dict]:
        return list(self.report.get("sessions") or [])

    def session(self, label: str, root: str | Path | None = None) -> dict | None:
        """The session (report.json ``sessions[k]``) of this label, else the one fitted from
        the folder ``root`` (folders named alike, ``a/captures`` and ``b/captures``, are
        labelled by their parents), or None."""
        found = next((s for s in self.sessions if s.get("label") == label), None)
        if found is None and root is not None:
            here = Path(root).resolve()
            found = next((s for s in self.sessions if s.get("captures")
                          and Path(s["captures"]).resolve() == here), None)
        return found

    def at_session(self, session: dict) -> Calibration:
        """The calibration as one of its sessions saw the rig: its placements (and its classic
        model's, and the geometric fit's where the report holds them per session) in place of
        the last session's."""
        rep = self.report
        tree = self.tree
        keys = (self.mount.report_keys if tree is None else
                ("sensor_T_camera" if tree.carried else "camera_T_base", "targets"))
        view = {**rep, **{k: session[k] for k in keys}}
        own = session.get("joints")  # --per-session: the joints as this session saw them
        if own:  # calibrated.urdf still holds the last session's
            view["_urdf_parameters"] = rep.get("_urdf_parameters", rep["parameters"])
            view["parameters"] = [
                {**p, "estimate": own[p["joint"]][p["component"]]["value"]}
                if p["kind"] == "joint" and p["component"] in own.get(p["joint"], {}) else p
                for p in rep["parameters"]]
        if tree is not None:  # the targets' placements of that session, their rows' figures kept
            view["targets"] = [{**t, "frame_T_board": s["frame_T_board"]}
                               for t, s in zip(rep["targets"], session["targets"], strict=True)]
        if session.get("classic"):
            view["classic"] = {**rep.get("classic", {}), **session["classic"]}
        geo = (rep.get("model") or {}).get("geometric")
        if geo and geo.get("sessions"):
            mine = next((g for g in geo["sessions"] if g.get("label") == session["label"]),
                        None)
            if mine is not None:
                view["model"] = {**rep["model"],
                                 "geometric": {**geo, **{k: mine[k] for k in keys}}}
        return Calibration(view, self.where)

    def residual(self) -> tuple[float, str]:
        """(its own RMS residual, what it is): its validation on other poses when it has one
        (the held-out figure new rows should reach), else the error a new row is expected to
        show (report.json ``accuracy.captured.expected_px_rms``, or for poses and points
        ``accuracy.captured.rows.expected_rms_mm``, at what the sensor measures; reports before
        it: ``expected_rms_mm``, at the report's point: the model's error and each pose's own)
        when it is above the in-sample residual on the rows kept, else that; px for images, mm
        for poses and points."""
        rep = self.report
        val = (rep.get("accuracy") or {}).get("validation")
        captured = (rep.get("accuracy") or {}).get("captured") or {}
        if self.kind == "images":
            if val and val.get("rms_px") is not None:
                return float(val["rms_px"]), "validation"
            own = float(rep["residuals_px"]["rms_after"])
            exp = captured.get("expected_px_rms")
        else:
            if val and val.get("rms_mm") is not None:
                return float(val["rms_mm"]), "validation"
            own = float(rep["errors"]["after"]["position_mm"]["rms"])
            # at what the sensor measures (the markers, the target's origin), not the tool's
            exp = (captured.get("rows") or captured).get("expected_rms_mm")
        if exp is not None and np.isfinite(exp) and exp > own:
            # what a new row shows: the in-sample residual is low by the degrees of freedom
            # the fit took, and misses the model's own error at a new pose
            return float(exp), "expected"
        return own, "in-sample"

    # ------------------------------------------------------------ the chain
    def joint_corrections(self, kin: KinematicModel, params: list | None = None) -> np.ndarray:
        """The full model's joint corrections (n, 6) for the chain of ``kin``, as report.json's
        parameters (or ``params``) give them (on the nominal chain)."""
        corr = np.zeros((kin.n, 6))
        names = list(kin.joint_names)
        for p in self.report["parameters"] if params is None else params:
            if p["kind"] == "joint":
                if p["joint"] not in names:
                    raise InputError(f"{self.where}: joint '{p['joint']}' is not on the chain of "
                                     f"{kin.source}", culprit=p["joint"])
                corr[names.index(p["joint"]), TWIST_LABELS.index(p["component"])] = \
                    p["estimate"]
        return corr

    def geometric_corrections(self, kin: KinematicModel) -> np.ndarray:
        """calibrated.urdf's joint corrections (n, 6) on the nominal chain: the geometric fit's
        with non-geometric terms, else the full model's."""
        geo = (self.report.get("model") or {}).get("geometric")
        if geo:
            try:
                return np.array([geo["corrections"][nm] for nm in kin.joint_names], float)
            except KeyError as exc:
                raise InputError(f"{self.where}: model.geometric has no joint {exc}",
                                 culprit=str(self.where)) from None
        # a session's view of a --per-session fit (:meth:`at_session`): the last session's
        return self.joint_corrections(kin, self.report.get("_urdf_parameters"))

    def recognise(self, kin: KinematicModel) -> str:
        """'nominal' or 'calibrated': which URDF of the calibration ``kin`` was loaded from (its
        chain's joint placements against the report's ``chain``); any other is bad input
        naming the joints that match neither. A report without ``chain`` (pincal 0.1) is taken
        as nominal."""
        chain = self.report.get("chain")
        if not chain:
            return "nominal"
        entries = {c["joint"]: c for c in chain}
        matches = {"nominal": [], "calibrated": []}
        neither = []
        for k, name in enumerate(kin.joint_names):
            c = entries.get(name)
            M = kin.nominal_placement(k)
            hit = [w for w in matches if c and np.abs(M - np.array(c[w])).max() < ORIGIN_TOL]
            for w in hit:
                matches[w].append(name)
            if not hit:
                neither.append(name)
        n = kin.n
        if len(matches["calibrated"]) == n and len(matches["nominal"]) < n:
            return "calibrated"
        if len(matches["nominal"]) == n:
            return "nominal"
        raise InputError(f"{kin.source} is neither the nominal nor the calibrated URDF of "
                         f"{self.where}: the origins of {', '.join(neither) or 'some joints'} "
                         "match neither (pass the URDF the calibration was fitted from, or its "
                         "calibrated.urdf)", culprit=kin.source)

    def chain(self, urdf: str | Path | KinematicModel) -> Chain:
        """The calibration on the chain of ``urdf`` (a path, or a chain already loaded): the
        nominal URDF or calibrated.urdf (:meth:`recognise`), each model's corrections on it."""
        tree = self.tree
        kin = (urdf if isinstance(urdf, KinematicModel)
               else KinematicModel.from_urdf(urdf, self.tool_frame) if tree is None
               else KinematicModel.from_urdf(urdf, tree.frames[0], frames=tree.frames[1:]))
        which = self.recognise(kin)
        full, geo = self.joint_corrections(kin), self.geometric_corrections(kin)
        classic = np.zeros_like(full)
        if which == "calibrated":  # what is left beyond the corrections calibrated.urdf holds
            full, classic = _relative(geo, full), _relative(geo, classic)
            geo = np.zeros_like(geo)
        return Chain(kin, which, full, geo, classic)

    def terms(self, kin: KinematicModel):
        """The non-geometric terms (report.json ``model.terms``) as a
        :class:`pincal.model.terms.TermSet`, or None (a geometric calibration)."""
        from .terms import TermSet

        entry = self.report.get("model") or {}
        if not entry.get("terms"):
            return None
        try:
            return TermSet.from_dict(entry, kin)
        except (KeyError, ValueError, TypeError) as exc:
            raise InputError(f"{self.where}: model.terms cannot be read ({exc})",
                             culprit=str(self.where)) from None

    def term_values(self) -> np.ndarray:
        return np.array([t["value"] for t in (self.report.get("model") or {}).get("terms", [])],
                        float)

    # ------------------------------------------------------------ its models
    def models(self, chain: Chain, markers=(), intrinsics: Intrinsics | None = None) -> list:
        """[(label, chain model with its chain held, x, placement indices)] of the calibration
        ('after'), of its geometric part when it has terms ('after_geometric': calibrated.urdf's
        model) and of its classic model ('before', when the report has one). ``markers``: the
        rows' marker names (points); ``intrinsics``: instead of the calibration's (a camera
        re-estimated by check). The placement indices are the sensor and target blocks' (the
        tracker's block alone for points: the markers are held with the chain)."""
        rep = self.report
        terms = self.terms(chain.kin)
        geo = (rep.get("model") or {}).get("geometric")
        entries = [("after", rep, chain.corrections)]
        if terms is not None:
            entries.append(("after_geometric", {**rep, **(geo or {})}, chain.geometric))
        if rep.get("classic"):
            entries.append(("before", {**rep, **rep["classic"]}, chain.classic))
        out = []
        for label, entry, corr in entries:
            with_terms = terms is not None and label == "after"
            S, G = self.placement.from_report(entry, self.where)
            pm = ParameterMap(chain.kin.joint_names, mount=self.mount_name,
                              terms=terms if with_terms else None, tree=self.tree)
            table = None
            if self.kind == "points":
                tp = entry.get("tool_points", rep.get("tool_points")) or {}
                missing = [m for m in markers if m not in tp]
                if missing:
                    raise InputError(f"marker '{missing[0]}' is not in the calibration "
                                     f"{self.where}", culprit=missing[0])
                table = np.array([tp[m] for m in markers], float)
            intr = intrinsics or (self._geometric_intrinsics() if label == "after_geometric"
                                  else self.intrinsics)
            model = chain_model(chain.kin, pm, S, G, intr, table).hold_chain()
            x = pm.with_joint_corrections(pm.zeros(), corr)
            if with_terms:
                x[pm.term_slice] = self.term_values()
            sb = pm.block(pm.sensor)
            free = (np.arange(sb.start, sb.start + 6) if self.kind == "points"
                    else pm.frame_indices())
            out.append((label, model, x, free))
        return out

    def _geometric_intrinsics(self) -> Intrinsics | None:
        """calibrated.urdf's model's intrinsics (the geometric fit refined its own)."""
        base = self.intrinsics
        ir = ((self.report.get("model") or {}).get("geometric") or {}).get("intrinsics")
        if base is None or not ir:
            return base
        return Intrinsics(np.array(ir["K"], float), np.array(ir["dist"], float),
                          base.image_size)

    def fit_model(self, chain: Chain) -> FitModel:
        """The fit's own model rebuilt on ``chain``: its parameter map (report.json's parameter
        names, in order), the vector at the calibration and the covariance over its
        identifiable set. The placements are in the fit's own tangent (their parameters the
        fit's estimates, their references placed so that the calibrated blocks result: the
        covariance's coordinates); intrinsics and markers (additive) are re-centred at their
        calibrated values; joint corrections and terms are the calibration's.
        A report of the paper's parameter set is refused (its D-H rows are not these)."""
        rep = self.report
        params = rep["parameters"]
        if any(p["kind"] == "dh" for p in params):
            raise InputError(f"{self.where}: a calibration of the paper's parameter set (--params "
                             "paper) cannot be rebuilt for predictions; fit with --params full",
                             culprit=str(self.where))
        kin = chain.kin
        terms = self.terms(kin)
        sessions = tuple(s["label"] for s in self.sessions) if len(self.sessions) > 1 else ()
        markers = tuple(self.tool_points or ()) if self.kind == "points" else ()
        per_session: dict = {}
        for p in params:  # --per-session: the joints with blocks of their own per session
            if p["kind"] == "session_joint":
                per_session.setdefault(p["joint"], set()).add(p["component"])
        pm = ParameterMap(kin.joint_names, intrinsics=any(p["kind"] == "intrinsics"
                                                          for p in params),
                          mount=self.mount_name, tool_points=markers, sessions=sessions,
                          terms=terms, tree=self.tree,
                          per_session={j: tuple(c for c in TWIST_LABELS if c in v)
                                       for j, v in per_session.items()} or None)
        names = [p["name"] for p in params]
        if list(pm.names) != names:
            bad = next((a for a, b in zip(pm.names, names, strict=False) if a != b), None)
            raise InputError(f"{self.where}: its parameters ({len(names)}) are not those of a "
                             f"fit of {kin.source} ({len(pm.names)}; first to differ: {bad})",
                             culprit=str(self.where))
        if sessions:
            pl = [self.placement.from_report(s, self.where) for s in self.sessions]
            S, G = np.array([a for a, _ in pl]), np.array([b for _, b in pl])
        else:
            S, G = self.placements
        table = None if not markers else np.array([self.tool_points[m] for m in markers])
        intr = self.intrinsics if self.kind == "images" else None
        model = chain_model(kin, pm, S, G, intr, table)
        x = pm.with_joint_corrections(pm.zeros(), chain.corrections)
        if terms is not None:
            x[pm.term_slice] = self.term_values()
        for p in params:
            if p["kind"] == "session_joint":
                x[pm.index(p["name"])] = p["estimate"]
        # the placements in the fit's own tangent: T = ref . exp(xi), xi the fit's estimate
        # (report.json parameters), ref = T exp(xi)^-1, and the covariance taken back there from
        # the calibrated tangent report.json gives it in (A^-1 C A^-T, A = J_r(xi) on each
        # block's free components: pincal.outputs.report.covariance.at_calibration). In the
        # calibrated tangent a block's held component (a board's ty at 0) moves with the free
        # ones, which a model holding it at zero there cannot follow: on a SCARA eye-in-hand rig
        # whose camera start was 1.7 rad off, target_px came out 0.2 px where the fit's own
        # model gives 0.0005 (the truth's 0.001)
        est = {p["name"]: p.get("estimate") for p in params}
        free, cov = self.covariance(names)
        pos = {int(i): k for k, i in enumerate(free)}
        A = np.eye(len(free))
        S_ref, G_ref = (np.array(r, float) for r in model._refs())
        for refs, blocks in ((S_ref, getattr(pm, "sensors", (pm.sensor,))),
                             (G_ref, getattr(pm, "targets", (pm.target,)))):
            for k, nm in enumerate(blocks):
                sl = pm.slice(nm)
                xi = np.array([est.get(n) or 0.0 for n in pm.names[sl]], float)
                if xi.size != 6 or not np.any(xi):
                    continue
                refs[k] = refs[k] @ np.linalg.inv(exp6(xi))
                x[sl] = xi
                idx = [i for i in range(sl.start, sl.stop) if i in pos]
                if idx:
                    Jr = jexp6(xi)[np.ix_([i - sl.start for i in idx],
                                          [i - sl.start for i in idx])]
                    A[np.ix_([pos[i] for i in idx], [pos[i] for i in idx])] = Jr
        model.sensor_ref, model.target_ref = S_ref, G_ref
        Ai = np.linalg.inv(A)
        held = (rep.get("covariance") or {}).get("held_intrinsics")
        if held is not None:  # the response to the held intrinsics, taken back the same way
            held = (Ai @ np.array(held["sensitivity"], float),
                    np.array(held["covariance"], float))
        return FitModel(model, x, free, Ai @ cov @ Ai.T, names, held)

    def covariance(self, names: list[str]) -> tuple[np.ndarray, np.ndarray]:
        """(indices into ``names`` of the identifiable parameters, their covariance (F, F)):
        report.json's ``covariance`` (full precision), else rebuilt from
        ``parameter_correlations`` and the stds (reports before it: correlations to 6
        decimals)."""
        rep = self.report
        entry = rep.get("covariance")
        if entry:
            free_names, C = entry["names"], np.array(entry["matrix"], float)
        else:
            pc = rep["parameter_correlations"]
            free_names = pc["names"]
            std = {p["name"]: p["std"] or 0.0 for p in rep["parameters"]}
            s = np.array([std[n] for n in free_names], float)
            C = np.array(pc["matrix"], float).reshape(len(s), len(s)) * np.outer(s, s)
        index = {n: i for i, n in enumerate(names)}
        missing = [n for n in free_names if n not in index]
        if missing:
            raise InputError(f"{self.where}: covariance names '{missing[0]}', not a parameter",
                             culprit=str(self.where))
        return np.array([index[n] for n in free_names], int), C

    def pose_noise(self):
        """Each pose's own error (:class:`pincal.identify.pose_noise.PoseNoise`) of report.json
        ``noise``, None in reports before it."""
        from .noise import PoseNoise

        return PoseNoise.from_report(self.report.get("noise"))

    def unseen_directions(self) -> dict:
        """{fixed parameter: {parameter: coefficient}}: the combinations the data could not
        see (report.json ``identifiability.unseen_directions``; {} before it was written)."""
        return dict((self.report.get("identifiability") or {}).get("unseen_directions") or {})


@dataclass(frozen=True)
class FitModel:
    """The fit's own chain model at the calibration (:meth:`Calibration.fit_model`)."""

    model: object
    x: np.ndarray
    free: np.ndarray
    """Indices of the identifiable parameters."""
    covariance: np.ndarray
    """(F, F) over ``free``."""
    names: list
    held_intrinsics: tuple | None = None
    """(A (F, 9), C_k (9, 9)) when the fit held intrinsics of known covariance (report.json
    ``covariance.held_intrinsics``), A in the fit's own tangent."""
