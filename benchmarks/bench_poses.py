"""Pose blending on three ARAP-handle poses of the figure mesh: the bounds, realized errors, IK.

    .venv/bin/python benchmarks/bench_poses.py [--faces 1000] [--samples 200] [--json out.json]

1. Bounds of the per-face blend (`jaxinterp.blend_pose_jacobians`), over every face and the
   sampled weights (the B-spline weights of `Keyframes` at 41 times, and `--samples` random
   convex weights): the max of `log D_w - sum w_i log D_i` and of `log K_w - sum w_i log K_i`
   (singular values by NumPy's SVD), and how often (faces x samples) each blend breaks them
   (by more than 1e-9).
2. Realized frames (LG-ARAP, `PoseBlend(realize="arap")`) at 7 weight rows: mean and max
   |K_err|, |D_err| against the per-face hull bound (`pose_distortion_error`, Eq. 5-6 for two
   poses) and against the weighted bound of log blending.
3. IK (`pose_ik`, Levenberg-Marquardt, `rigid=False`): two handles, targets made by known
   weights; steps, time (first call with compilation, then warm), handle error relative to the
   targets' bounding-box diagonal, and the weights' error.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
import optimistix as optx  # noqa: E402

try:
    import jaxinterp as ji
except ImportError:  # run from a checkout without installing
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
    import jaxinterp as ji

from jaxinterp._cli._demo import ARM_ANGLE, LEG_ANGLE, _rotate, figure_handles  # noqa: E402


def three_poses(n_faces: int):
    """The rest figure, its demo ARAP pose (arm up, leg swung), and the mirrored gesture."""
    mesh = ji.demo_mesh("figure", n_faces)
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    h, y = figure_handles(V)
    P1 = ji.deform.arap(V, F, h, y)
    # the opposite gesture: the same regions turned the other way, by half the angles
    lo, hi = V.min(axis=0), V.max(axis=0)
    height = hi[1] - lo[1]
    hand = V[:, 0] > 0.88 * hi[0]
    foot = (V[:, 1] < lo[1] + 0.10 * height) & (V[:, 0] < 0)
    y2 = V[h].copy()
    sel_hand, sel_foot = hand[h], foot[h]
    shoulder = np.array([0.27 * hi[0], V[hand, 1].mean()])
    hip = np.array([0.7 * V[foot, 0].mean(), lo[1] + 0.45 * height])
    y2[sel_hand] = _rotate(V[h][sel_hand], shoulder, -0.5 * ARM_ANGLE)
    y2[sel_foot] = _rotate(V[h][sel_foot], hip, -0.6 * LEG_ANGLE)
    P2 = ji.deform.arap(V, F, h, y2)
    return np.stack([V, P1, P2]), F


def log_KD(J):
    s = np.linalg.svd(np.asarray(J), compute_uv=False)
    return np.log(s[..., 0] / s[..., 1]), np.log(s[..., 0] * s[..., 1])


def bounds(P, F, samples: int, rng) -> dict:
    pb = ji.PoseBlend(P, F)
    J = np.asarray(pb.pose_jacobians())
    theta = np.asarray(ji.pose_angles(J, pb.pose_rotations()))
    kf = ji.Keyframes(P, [0.0, 1.0, 2.0], F)
    W = np.concatenate(
        [np.asarray(kf.weights(np.linspace(0, 2, 41))), rng.dirichlet(np.ones(3), samples)]
    )
    lK, lD = log_KD(J)
    out = {"weight_rows": len(W), "faces": len(F)}
    kernel = jax.jit(
        jax.vmap(ji.blend_pose_jacobians, in_axes=(None, 0, None, None)), static_argnums=3
    )
    for blend in ("log", "linear", "sqrt"):
        Kw, Dw = log_KD(kernel(J, W, theta, blend))
        dD = Dw - W @ lD
        dK = Kw - W @ lK
        out[blend] = {
            "max_abs_logD_minus_sum": float(np.abs(dD).max()),
            "max_logK_minus_sum": float(dK.max()),
            "D_broken_fraction": float(np.mean(np.abs(dD) > 1e-9)),
            "K_broken_fraction": float(np.mean(dK > 1e-9)),
        }
    return out


def realized(P, F, rng) -> list[dict]:
    kf = ji.Keyframes(P, [0.0, 1.0, 2.0], F)
    W = np.concatenate(
        [
            np.asarray(kf.weights(np.array([0.5, 1.0, 1.5]))),
            np.full((1, 3), 1 / 3),
            rng.dirichlet(np.ones(3), 3),
        ]
    )
    rows = []
    for blend in ("log", "linear"):
        pb = ji.PoseBlend(P, F, blend=blend, realize="arap")
        start = time.perf_counter()
        X = np.asarray(pb(W))
        seconds = time.perf_counter() - start
        hull = [np.abs(np.asarray(e)) for X_ in X for e in ji.pose_distortion_error(pb, X_)]
        Kh, Dh = np.array(hull[0::2]), np.array(hull[1::2])
        wtd = [
            np.abs(np.asarray(e))
            for X_, w in zip(X, W, strict=True)
            for e in ji.pose_distortion_error(pb, X_, w)
        ]
        Kw, Dw = np.array(wtd[0::2]), np.array(wtd[1::2])
        flips = int(sum(np.asarray(ji.flipped_faces(X_, F)).sum() for X_ in X))
        rows.append(
            {
                "blend": blend,
                "hull": [Kh.mean(), Kh.max(), Dh.mean(), Dh.max()],
                "weighted": [Kw.mean(), Kw.max(), Dw.mean(), Dw.max()],
                "flipped": flips,
                "seconds_with_compile": seconds,
            }
        )
    return rows


def ik(P, F, realize: str) -> dict:
    pb = ji.PoseBlend(P, F, realize=realize)
    V = P[0]
    handles = np.array([int(np.argmax(V[:, 0])), int(np.argmin(V[:, 1] - 0.3 * V[:, 0]))])
    w_true = np.array([0.2, 0.45, 0.35])
    X = np.asarray(pb(w_true))
    diag = float(np.linalg.norm(X.max(axis=0) - X.min(axis=0)))
    out = {"handles": handles.tolist(), "w_true": w_true.tolist(), "diagonal": diag}
    out["realize"] = realize
    for name in ("first call (compiles)", "warm call"):
        start = time.perf_counter()
        r = ji.pose_ik(pb, handles, X[handles], rigid=False, atol=1e-6 * diag, rtol=1e-8)
        jax.block_until_ready(r.weights)
        out[name] = {
            "seconds": time.perf_counter() - start,
            "steps": int(r.steps),
            "max_handle_error_over_diagonal": float(np.max(r.handle_error)) / diag,
            "weights": np.asarray(r.weights).tolist(),
            "max_weight_error": float(np.abs(np.asarray(r.weights) - w_true).max()),
            "converged": bool(r.result == optx.RESULTS.successful),
        }
    return out


def print_bounds(b: dict) -> None:
    print(f"1. per-face bounds over {b['faces']} faces x {b['weight_rows']} weight rows")
    print(f"{'blend':>7} {'max|dlogD|':>12} {'max dlogK':>12} {'D broken':>9} {'K broken':>9}")
    for blend in ("log", "linear", "sqrt"):
        r = b[blend]
        print(
            f"{blend:>7} {r['max_abs_logD_minus_sum']:12.3e} {r['max_logK_minus_sum']:12.3e}"
            f" {100 * r['D_broken_fraction']:8.2f}% {100 * r['K_broken_fraction']:8.2f}%"
        )


def print_realized(rows: list[dict]) -> None:
    print("\n2. LG-ARAP frames at 7 weight rows: |K_err|, |D_err| (mean / max)")
    print(
        f"{'blend':>7} {'bound':>9} {'mean|K|':>10} {'max|K|':>10} {'mean|D|':>10} {'max|D|':>10}"
    )
    for r in rows:
        for bound in ("hull", "weighted"):
            v = r[bound]
            print(f"{r['blend']:>7} {bound:>9} {v[0]:10.3e} {v[1]:10.3e} {v[2]:10.3e} {v[3]:10.3e}")
        print(f"{'':>7} flipped faces {r['flipped']}, {r['seconds_with_compile']:.1f} s")


def print_ik(k: dict) -> None:
    print(
        f"\n3. IK ({k['realize']} frames), two handles {k['handles']}, targets from"
        f" w = {k['w_true']}, LM, rigid=False"
    )
    for name in ("first call (compiles)", "warm call"):
        r = k[name]
        print(
            f"{name:>22}: {r['steps']} steps, {r['seconds']:.2f} s, max handle error"
            f" {r['max_handle_error_over_diagonal']:.2e} x diagonal, weight error"
            f" {r['max_weight_error']:.2e}, converged {r['converged']}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--faces", type=int, default=1000)
    parser.add_argument("--samples", type=int, default=200)
    parser.add_argument("--json", default=None)
    parser.add_argument("--ik-realize", default="lscm", choices=("lscm", "arap"))
    parser.add_argument("--skip", nargs="*", default=(), choices=("bounds", "realized", "ik"))
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    P, F = three_poses(args.faces)
    print(f"figure mesh: {P.shape[1]} vertices, {len(F)} faces, 3 ARAP-handle poses\n")
    data: dict = {}
    if "bounds" not in args.skip:
        data["bounds"] = bounds(P, F, args.samples, rng)
        print_bounds(data["bounds"])
    if "realized" not in args.skip:
        data["realized"] = realized(P, F, rng)
        print_realized(data["realized"])
    if "ik" not in args.skip:
        data["ik"] = ik(P, F, args.ik_realize)
        print_ik(data["ik"])
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(data, indent=2, default=float))


if __name__ == "__main__":
    main()
