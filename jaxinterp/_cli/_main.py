"""The `jaxinterp` command line: `main`, which runs a subcommand and turns its failures into
exit statuses.

Exit status: 0 on success, 2 for a usage error (argparse), 1 for an input error (a missing or
malformed file, mismatched connectivity, a flipped target face, an output that would overwrite an
input or a non-empty output folder, a mesh too large for the available memory), reported as one
line on stderr, and 130 after a Ctrl-C (`_interrupts`: never lost; while frames are computed, it
takes effect when their batch is done, and a second one stops at once). The memory estimate
(`jaxinterp.solve._memory`) is checked for the whole run before anything is computed;
`JAXINTERP_MEMORY_LIMIT` sets the memory taken as available (`2G`, `512M`) or turns the check off
(`off`).

Every file a run writes is written complete into the run's temporary folder inside the output
folder, recorded with its content hash in the run's manifest `.jaxinterp-run.json` (with the
content hashes of the inputs and the options), then renamed into place (`_run_record`): a run
that is killed leaves complete files, never a truncated frame. `--resume` finishes an interrupted
run (`_resume`); `--force` deletes only the files that a manifest records this tool writing there
(never an input). JSON reports are strict JSON (`null`, with a `null_reason`, for a value that is
not finite).

The subcommands: `interpolate` (`_run`), `report` (`_report`), `animate` (`_animate`) and `demo`
(`_demo`); their modules are imported only when the command runs.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

from ._args import PROG
from ._collector import collector_off, frozen_at_exit
from ._inputs import InputError, _jax, _one_line
from ._interrupts import INTERRUPTED, Interrupts
from ._parser import build_parser


def _run_demo(args: argparse.Namespace) -> int:
    """The `demo` command (`_demo.run_demo`, its table printed as it goes)."""
    _jax()
    from . import _demo

    kwargs = {"n_faces": args.faces, "n_frames": args.frames, "deformation": args.deformation}
    try:
        _demo.run_demo(
            pathlib.Path(args.out),
            progress=lambda line: print(line, flush=True),
            **{k: v for k, v in kwargs.items() if v is not None},
        )
    except (ValueError, OSError) as err:
        raise InputError(_one_line(err)) from None
    return 0


def _run_command(args: argparse.Namespace) -> int:
    """Runs the subcommand `args.command`; returns its exit status. `demo` (many programs
    traced in one run) keeps the garbage collector on; the others run without it
    (`_collector.collector_off`)."""
    if args.command == "demo":
        return _run_demo(args)
    with collector_off():
        if args.command == "interpolate":
            from ._run import interpolate

            return interpolate(args)
        if args.command == "report":
            from ._report import report

            return report(args)
        from ._animate import animate

        return animate(args)


def main(argv: list[str] | None = None) -> int:
    """Run the `jaxinterp` command line; returns the exit status."""
    args = build_parser().parse_args(argv)
    frozen_at_exit()
    interrupts = Interrupts()
    try:
        with interrupts.installed():
            code = _run_command(args)
            interrupts.check()  # a Ctrl-C that Python lost on the way (a gc callback's)
            return code
    except InputError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return INTERRUPTED
    except OSError as err:  # an unwritable --out or --json: a folder under a file, read-only
        where = f" {err.filename}" if err.filename else ""
        print(f"{PROG}: error: cannot use{where}: {err.strerror or err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
