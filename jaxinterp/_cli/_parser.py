"""The `jaxinterp` argument parser: the subcommands, their options and their help.

    jaxinterp interpolate SOURCE TARGET --frames 16 --blend log --realize arap --out DIR [--resume]
    jaxinterp report SOURCE TARGET FRAME... [--json PATH]
    jaxinterp demo [--out DIR] [--faces N] [--frames N]
    jaxinterp animate KEY0 KEY1 KEY2 ... --times 0,1,3 --spline bspline --fps 10 --out DIR

A bad value is argparse's usage error (exit status 2); nothing here imports JAX, so `--help` and
usage errors are immediate.
"""

from __future__ import annotations

import argparse

from ._animate import add_parser as add_animate
from ._args import (
    BLENDS,
    PROG,
    _face_count,
    _finite_float,
    _frame_count,
    _positive_float,
    _positive_int,
)
from ._realize_names import realization_names


def build_parser() -> argparse.ArgumentParser:
    """The parser of `jaxinterp` and its subcommands; `args.command` names the one given."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description=(
            "Planar shape interpolation with logarithmic metric blending (Feldman & Ben-Chen,"
            " SIGGRAPH 2025). Interpolate between two poses of a triangle mesh, and measure the"
            " conformal (K) and area (D) distortion errors of the frames (Eq. 5-6)."
        ),
        epilog=(
            "Exit status: 0 on success, 2 for a usage error, 1 for an input error (missing or"
            " malformed file, mismatched connectivity, flipped target face, an output that would"
            " overwrite an input or a non-empty output folder without --force, a mesh too large"
            " for the available memory; JAXINTERP_MEMORY_LIMIT=2G sets the memory taken as"
            " available, JAXINTERP_MEMORY_LIMIT=off skips that check)."
        ),
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser(
        "interpolate",
        help="interpolate between two meshes; write frames, an animation and a distortion report",
        description=(
            "Interpolate from SOURCE to TARGET (OBJ or OFF planar triangle meshes with the same"
            " faces, no face flipped in the target) and write into --out: the frames"
            " (frame_000.obj, ...), an animation (animation.gif), the figures errors.png (texture,"
            " |K_err| and |D_err| at the frame nearest t = 0.5), histograms.png and curves.png"
            " (log K(t), log D(t) of selected faces), and report.json (per frame: t, mean and max"
            " |K_err| and |D_err|, flipped faces and the solver statistics)."
        ),
    )
    p.add_argument("source", metavar="SOURCE", help="the source mesh (.obj or .off), t = 0")
    p.add_argument("target", metavar="TARGET", help="the target mesh (.obj or .off), t = 1")
    p.add_argument(
        "--out",
        "-o",
        required=True,
        metavar="DIR",
        help="the output folder (created if missing; must be empty unless --force)",
    )
    when = p.add_mutually_exclusive_group()
    when.add_argument(
        "--frames",
        "-n",
        type=_frame_count,
        default=16,
        metavar="N",
        help="the number of frames, at t = linspace(0, 1, N) (default 16; at least 2)",
    )
    when.add_argument(
        "--t",
        type=_finite_float,
        default=None,
        metavar="T",
        help=(
            "compute one frame at this time instead (no animation, no curves); t outside [0, 1] "
            "extrapolates"
        ),
    )
    p.add_argument(
        "--blend",
        choices=BLENDS,
        default="log",
        help=(
            "the blending: log (the paper's, Eq. 3), linear (Chen et al. 2013, Eq. 2) or sqrt "
            "(Alexa et al. 2000, Eq. 4); default log"
        ),
    )
    p.add_argument(
        "--realize",
        choices=realization_names() or None,
        default="arap",
        help="the realization, by its name in jaxinterp.realize.registry(); default arap",
    )
    p.add_argument(
        "--force",
        "-f",
        action="store_true",
        help=(
            "write into a non-empty output folder: the files an earlier run recorded writing there"
            " (in .jaxinterp-run.json, with their content) are deleted first; inputs and files"
            " the tool did not write are never deleted"
        ),
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help=(
            "finish an interrupted run in --out (no --force needed): frames already there that are"
            " complete (they load, with the source's vertices and faces) are kept, the others"
            " computed; report.json and the figures cover all frames. The options must be those"
            " of the interrupted run"
        ),
    )
    p.add_argument(
        "--format",
        choices=("gif", "mp4"),
        default="gif",
        help="the animation format: gif (Pillow) or mp4 (needs ffmpeg on the PATH); default gif",
    )
    p.add_argument("--no-animation", action="store_true", help="do not write the animation")
    p.add_argument(
        "--no-figures",
        action="store_true",
        help="do not write the PNG figures (report.json is still written)",
    )
    p.add_argument(
        "--color",
        choices=("D", "K", "texture", "none"),
        default="D",
        help=(
            "what colours the animation's faces: |D_err| (default), |K_err|, a checkerboard "
            "texture of the source, or nothing"
        ),
    )
    p.add_argument(
        "--color-max",
        type=_positive_float,
        default=None,
        metavar="X",
        help=(
            "the upper colour limit of |K_err| and |D_err| in errors.png and the animation"
            " (default: their largest value over all frames of the run, one scale per error);"
            " give the same X to runs that are to be compared by eye"
        ),
    )
    p.add_argument(
        "--fps",
        type=_positive_float,
        default=10.0,
        help="frames per second of the animation (default 10)",
    )
    p.add_argument(
        "--frame-format",
        choices=("obj", "off"),
        default="obj",
        help="the file type of the frames (default obj)",
    )
    p.add_argument(
        "--batch",
        type=_positive_int,
        default=8,
        metavar="B",
        help=(
            "frames computed per batched (vmapped) call; the progress bar advances per batch "
            "(default 8)"
        ),
    )
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="show a progress bar on stderr (default: when stderr is a terminal)",
    )

    r = sub.add_parser(
        "report",
        help="the distortion errors of frames made by any tool",
        description=(
            "Compute the distortion errors (Eq. 5-6) of FRAME meshes between SOURCE and TARGET:"
            " per frame the mean and max |K_err| and |D_err| and the number of flipped faces."
            " Every file must have the source's vertices count and faces, row for row."
        ),
    )
    r.add_argument("source", metavar="SOURCE", help="the source mesh (.obj or .off)")
    r.add_argument("target", metavar="TARGET", help="the target mesh (.obj or .off)")
    r.add_argument("frames", metavar="FRAME", nargs="+", help="frame meshes to measure")
    r.add_argument(
        "--json",
        metavar="PATH",
        default=None,
        help="also write the report as JSON to PATH ('-': print only the JSON, on stdout)",
    )

    d = sub.add_parser(
        "demo",
        help="run the demo on a built-in shape",
        description=(
            "Interpolate a built-in shape (a figure outline) to a deformed pose of it with every"
            " blending and realization, write the frames, animations and a summary into --out"
            " (files there are overwritten), and print a table of the distortion errors at"
            " t = 0.5."
        ),
    )
    d.add_argument(
        "--out",
        "-o",
        default="demo_out",
        metavar="DIR",
        help="the output folder of the demo (default demo_out)",
    )
    d.add_argument(
        "--faces",
        type=_face_count,
        default=1000,
        metavar="N",
        help="faces of the built-in mesh, about (default 1000; at least 8)",
    )
    d.add_argument(
        "--frames",
        type=_frame_count,
        default=None,
        metavar="N",
        help="frames per method of the demo's animations (default: the demo's, 9)",
    )
    d.add_argument(
        "--deformation",
        choices=("tutte", "arap", "cauchy"),
        default="tutte",
        help=(
            "the built-in target: tutte (high distortion, the default), arap (handles: low "
            "distortion) or cauchy (conformal)"
        ),
    )
    add_animate(sub)  # the `animate` command (keyframes)
    return parser
