"""The command line: the only module that prints to the terminal or exits.

Exit status: 0 on success, 2 on bad input (a one-line message naming the file, line, joint or
frame at fault, no traceback), 1 on an internal failure.
"""

from __future__ import annotations

import argparse
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

from . import __version__
from .errors import InputError, PincalError


def _table(headers: list[str], rows: list[list], floatfmt: str = "{:.4f}") -> str:
    def fmt(v):
        if isinstance(v, float):
            return "-" if np.isnan(v) else floatfmt.format(v)
        return str(v)

    cells = [[fmt(v) for v in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) for i, h in enumerate(headers)]
    line = "  ".join(h.rjust(w) for h, w in zip(headers, widths, strict=True))
    out = [line, "  ".join("-" * w for w in widths)]
    out += ["  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) for r in cells]
    return "\n".join(out)


def _dh_rows(table) -> list[list]:
    rows = []
    for r in table.rows():
        rows.append([r["row"], np.degrees(r["theta"]), r["d"] * 1e3, r["a"] * 1e3,
                     np.degrees(r["alpha"])])
    return rows


# ------------------------------------------------------------------------------------- info
def cmd_info(args) -> int:
    from .dh import dh_table
    from .model import KinematicModel

    urdf = Path(args.urdf)
    tool = args.tool_frame or KinematicModel.default_tool_frame(urdf)
    kin = KinematicModel.from_urdf(urdf, tool)
    print(f"{urdf}: chain from the root to '{tool}'"
          + ("" if args.tool_frame else " (guessed; choose with --tool-frame)"))
    lo, hi = kin.limits()
    print(_table(["joint", "type", "lower [deg]", "upper [deg]"],
                 [[c.name, c.kind, np.degrees(l_), np.degrees(h_)]
                  for c, l_, h_ in zip(kin.chain, lo, hi, strict=True)], "{:.1f}"))
    for conv in ("classic", "modified"):
        t = dh_table(kin, conv)
        print(f"\n{conv} D-H at the zero pose (theta, alpha [deg]; d, a [mm]):")
        print(_table(["row", "theta", "d", "a", "alpha"], _dh_rows(t), "{:.3f}"))
    print(f"\nframes: {', '.join(f for f in kin.frame_names if f != 'universe')}")
    return 0


# ------------------------------------------------------------------------------------- demo
def cmd_demo(args) -> int:
    from .dh import dh_table
    from .model import KinematicModel
    from .robots import robot

    spec = robot("offset7")
    kin = KinematicModel.from_urdf(spec.urdf, spec.tool_frame)
    print(f"pincal {__version__} demo: the paper's offset 7-DoF arm ({spec.urdf})")
    print(_table(["row", "theta", "d", "a", "alpha"], _dh_rows(dh_table(kin)), "{:.3f}"))
    from .benchmarking import time_corner_jacobian

    t, shape = time_corner_jacobian(kin, n_images=70, repeats=5)
    print(f"\nanalytic Jacobian of {shape[0]} corner coordinates x {shape[1]} parameters: "
          f"{t * 1e3:.1f} ms")
    print("\nNot built yet: simulate, fit and evaluate (issues 3-6). This demo will simulate the "
          "paper's protocol, fit and print the before/after table once they are.")
    return 0


# ------------------------------------------------------------------------------------- main
EXAMPLES = {
    "info": "python -m pincal info robots/offset7.urdf --tool-frame flange",
    "demo": "python -m pincal demo",
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pincal",
        description="Kinematic calibration of a serial arm from images of a board on its tool.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n" + "\n".join(f"  {v}" for v in EXAMPLES.values()))
    p.add_argument("--version", action="version", version=f"pincal {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks of internal errors")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    def add(name, help_, fn):
        sp = sub.add_parser(name, help=help_, description=help_,
                            formatter_class=argparse.RawDescriptionHelpFormatter,
                            epilog=f"example:\n  {EXAMPLES[name]}")
        sp.set_defaults(func=fn)
        return sp

    sp = add("info", "show a URDF's chain, its D-H tables and frames", cmd_info)
    sp.add_argument("urdf", help="the robot's URDF file")
    sp.add_argument("--tool-frame", help="the frame the board is fixed to (default: a guess)")

    sp = add("demo", "run the paper's arm end to end on simulated images", cmd_demo)
    sp.add_argument("out", nargs="?", default=None, help="output folder (default: a temp folder)")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    t0 = time.perf_counter()
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"pincal: error: {exc}", file=sys.stderr)
        return 2
    except PincalError as exc:
        if args.debug:
            raise
        print(f"pincal: internal error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("pincal: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - a last resort: one line, not a traceback
        if args.debug:
            raise
        msg = textwrap.shorten(f"{type(exc).__name__}: {exc}", 300)
        print(f"pincal: internal error ({msg}); rerun with --debug for the traceback",
              file=sys.stderr)
        return 1
    finally:
        if getattr(args, "command", None) not in (None, "info"):
            print(f"[{args.command}: {time.perf_counter() - t0:.1f} s]", file=sys.stderr)
