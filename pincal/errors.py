"""One exception root for pincal.

:class:`InputError` and its subclasses are the user's to fix (a file, a line, a joint or a frame
is at fault); the command line turns them into exit status 2 and a one-line message. Any other
:class:`PincalError` is an internal failure (exit status 1).
"""

from __future__ import annotations

from collections.abc import Iterable


class PincalError(Exception):
    """Root of every error pincal raises on purpose."""


class ModelError(PincalError, ValueError):
    """A model (pincal.model) asked what it cannot answer: arrays of the wrong shape, a mount or
    convention it does not know, observations without the sessions or targets they need. The
    caller's mistake, not the user's (exit status 1); a ValueError too, for callers that test
    their inputs by trying them."""


class InputError(PincalError):
    """Bad input: the message names the culprit (file, line, column, key, joint or frame)."""

    def __init__(self, message: str, *, culprit: str | None = None):
        super().__init__(message)
        self.culprit = culprit


class URDFError(InputError):
    """A URDF file that cannot be read or does not describe a usable chain."""

    def __init__(self, path: str, problem: str):
        super().__init__(f"{path}: {problem}", culprit=str(path))
        self.path = str(path)
        self.problem = problem


def _listing(valid: Iterable[str], limit: int = 40) -> str:
    valid = list(valid)
    shown = ", ".join(valid[:limit])
    return shown + (f", ... ({len(valid)} in all)" if len(valid) > limit else "")


class FrameNotFound(InputError):
    """A frame name that the URDF does not have."""

    def __init__(self, frame: str, valid: Iterable[str], where: str = "the URDF"):
        valid = list(valid)
        super().__init__(
            f"frame '{frame}' is not in {where}; valid frames: {_listing(valid)}", culprit=frame
        )
        self.frame = frame
        self.valid = valid


class JointNameError(InputError):
    """A joint name that is not a movable joint of the chain (or of the URDF)."""

    def __init__(self, joint: str, valid: Iterable[str], where: str, of: str = "the chain"):
        valid = list(valid)
        super().__init__(
            f"{where}: joint '{joint}' is not a movable joint of {of}; valid joints: "
            f"{_listing(valid)}",
            culprit=joint,
        )
        self.joint = joint
        self.valid = valid


class MissingColumnError(JointNameError):
    """Joints on the chain that a table (joints.csv, poses.csv, ...) has no column for."""

    def __init__(self, missing: Iterable[str], needed: Iterable[str], where: str,
                 chain: str = "the chain"):
        missing, needed = list(missing), list(needed)
        many = len(missing) > 1
        InputError.__init__(
            self,
            f"{where}: joint '{missing[0]}' is on {chain} but has no column"
            + (f" (nor have {', '.join(missing[1:])})" if many else "")
            + f"; the chain needs the columns: {_listing(needed)}",
            culprit=missing[0],
        )
        self.joint = missing[0]
        self.valid = needed
        self.missing = missing
        self.needed = needed


class CaptureError(InputError):
    """A problem in a capture folder, located by file and line/column or key."""

    def __init__(self, path: str, problem: str, *, line: int | None = None,
                 column: str | int | None = None, key: str | None = None):
        where = str(path)
        if line is not None:
            where += f", line {line}"
        if column is not None:
            where += f", column {column}"
        if key is not None:
            where += f", key '{key}'"
        super().__init__(f"{where}: {problem}", culprit=str(path))
        self.path = str(path)
        self.line = line
        self.column = column
        self.key = key
        self.problem = problem
