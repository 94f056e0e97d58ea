"""The ``jaxcell`` command line. Errors print one readable line and exit non-zero."""

import argparse
import json
import os
import sys
import tempfile


def _write_atomic(path: str, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file and rename (never half-written)."""
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=".tmp-", suffix=os.path.basename(path))
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _positive(name):
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}")
        if not value > 0:
            raise argparse.ArgumentTypeError(f"{name} = {text} must be > 0")
        return value

    return parse


def _cmd_demo(args) -> int:
    import jax.numpy as jnp
    import numpy as np

    from . import NeoHookean, compress_between_plates, plate_compression_problem

    problem = plate_compression_problem(
        radius=args.cell_radius,
        material=NeoHookean(G=args.G, nu=args.nu),
        tension=args.gamma,
        max_approach=args.compression * 2.0 * args.cell_radius,
        refinement=args.refinement,
    )
    loads = jnp.linspace(0.0, 1.0, args.steps + 1)[1:]
    res = compress_between_plates(problem, loads)
    rows = {
        "approach_um": np.asarray(res.approach_um).tolist(),
        "force_pN": np.asarray(res.force_pN).tolist(),
        "hertz_pN": np.asarray(res.hertz_pN).tolist(),
        "volume_change": np.asarray(res.volume_change).tolist(),
        "max_penetration_um": np.asarray(res.max_penetration_um).tolist(),
    }
    if args.out:
        lines = ["approach_um,force_pN,hertz_pN,volume_change"] + [
            f"{a:.8g},{f:.8g},{h:.8g},{v:.3e}"
            for a, f, h, v in zip(rows["approach_um"], rows["force_pN"], rows["hertz_pN"], rows["volume_change"])
        ]
        _write_atomic(args.out, "\n".join(lines) + "\n")
    if args.json:
        print(json.dumps({"problem": "plate_compression", "cell_radius_um": args.cell_radius, "G_Pa": args.G, "gamma_pN_per_um": args.gamma, **rows}))
    else:
        print(f"Cell R = {args.cell_radius} um, neo-Hookean G = {args.G} Pa, gamma = {args.gamma} pN/um, between plates")
        print(f"{'approach (um)':>14} {'D/2R':>7} {'force (pN)':>12} {'Hertz (pN)':>12} {'dV/V':>10}")
        for a, f, h, v in zip(rows["approach_um"], rows["force_pN"], rows["hertz_pN"], rows["volume_change"]):
            print(f"{a:14.4f} {a / (2 * args.cell_radius):7.3f} {f:12.3f} {h:12.3f} {v:10.2e}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="jaxcell", description="Differentiable cell mechanics in JAX (units: um, s, pN, Pa).")
    sub = parser.add_subparsers(dest="command")
    demo = sub.add_parser("demo", help="compress a cell between two plates (the default job)")
    demo.add_argument("--G", type=_positive("G"), default=185.0, help="shear modulus, Pa (default 185)")
    demo.add_argument("--nu", type=float, default=0.5, help="Poisson ratio (default 0.5, incompressible)")
    demo.add_argument("--gamma", type=float, default=31.0, help="cortical tension, pN/um (default 31)")
    demo.add_argument("--cell-radius", type=_positive("cell radius"), default=4.0, help="um (default 4)")
    demo.add_argument("--compression", type=_positive("compression"), default=0.25, help="final approach / diameter (default 0.25)")
    demo.add_argument("--steps", type=int, default=10, help="load steps reported (default 10)")
    demo.add_argument("--refinement", type=int, default=4, help="mesh refinement level >= 1 (default 4)")
    demo.add_argument("--json", action="store_true", help="print one JSON object")
    demo.add_argument("--out", help="write the curve as CSV (atomically)")
    demo.set_defaults(func=_cmd_demo)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        args = parser.parse_args(["demo", *(argv or [])])
    from ._config import enable_compilation_cache
    from ._validate import ParameterError
    from .mesh import MeshQualityError
    from .solvers import SolverError

    try:
        enable_compilation_cache()
    except OSError:
        pass
    try:
        return args.func(args)
    except (ParameterError, MeshQualityError, SolverError, ValueError, OSError) as exc:
        print(f"jaxcell: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("jaxcell: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
