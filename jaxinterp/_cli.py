"""The `jaxinterp` command line."""

import argparse
import sys


def _demo(args: argparse.Namespace) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    import jaxinterp as ji

    mesh = ji.demo_mesh("figure", n_faces=args.faces)
    V0, F = mesh.vertices, mesh.faces
    V1 = ji.deform.tutte(V0, F)
    print(f"demo: built-in figure outline, {mesh.n_faces} faces; target: Tutte embedding")
    print(
        f"{'blend':8} {'realize':8} {'mean|K_err|':>12} {'max|K_err|':>12} "
        f"{'mean|D_err|':>12} {'max|D_err|':>12}"
    )
    for realize in ("lscm", "arap"):
        for blend in ("linear", "sqrt", "log"):
            Vt = ji.Interpolator(V0, V1, F, blend=blend, realize=realize)(args.t)
            K, D = (np.abs(np.asarray(e)) for e in ji.distortion_error(V0, V1, Vt, F))
            print(
                f"{blend:8} {realize:8} {K.mean():12.5f} {K.max():12.5f} "
                f"{D.mean():12.5f} {D.max():12.5f}"
            )
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="jaxinterp",
        description="Planar shape interpolation with logarithmic metric blending.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="interpolate a built-in shape and print its distortions")
    demo.add_argument("--faces", type=int, default=1000, help="faces of the built-in mesh")
    demo.add_argument("--t", type=float, default=0.5, help="the time of the frame")
    demo.set_defaults(func=_demo)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
