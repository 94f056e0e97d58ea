"""Cost of gradients and of a fit (the calibration issue's performance goals).

    python benchmarks/bench_fit.py            # rewrites its section of RESULTS.md
    python benchmarks/bench_fit.py --quick    # fewer repeats, prints only

1. Value and Jacobian (forward mode, 2 parameters: G, mu) of the force curve of one indentation
   cycle against the forward run alone, and value and gradient (reverse mode, checkpointed) of
   a sum-of-squares loss; goal: at most 1.5 x the forward run.
2. Wall time of a two-parameter Levenberg-Marquardt fit of one cycle (1% noise, from
   (0.8 G, 1.3 mu)), including compilation, and of later fits (other noise draws; 5 at the
   first refinement, 1 at the next) with the compiled residuals; goal: at most 60 s on 2 CPU cores.

Cycle: thesis flat punch, 1 um at 5.1 um/s and back, Maxwell (185 Pa, 31 Pa s), gamma 31,
25 outputs, probe steps of 0.04 um (exponential update), refinements 2 and 3.
"""

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import _common  # noqa: E402


def run(refinements, repeats, fit_repeats=5):
    import jax
    import jax.numpy as jnp
    import numpy as np

    from fitting import ForceCurve, fit_least_squares
    from fitting.fit import CompiledResiduals, value_and_jacfwd
    from fitting.model import IndentationModel

    t = np.linspace(0.0, 2.0 / 5.1, 25)
    curve = ForceCurve(t, 1.0 - np.abs(5.1 * t - 1.0), np.zeros_like(t))
    truth = {"G": 185.0, "mu": 31.0, "gamma": 31.0}
    rows_grad, rows_fit = [], []
    for ref in refinements:
        model = IndentationModel(refinement=ref, max_depth_step=0.04)
        simulate = model.simulator(curve, truth)
        target = jnp.asarray(simulate(truth)) * 1.01

        def forces(p):
            return simulate({"G": p[0], "mu": p[1]})

        simulate_reverse = IndentationModel(refinement=ref, max_depth_step=0.04, adjoint="reverse").simulator(curve, truth)

        def loss(p):
            return jnp.sum((simulate_reverse({"G": p[0], "mu": p[1]}) - target) ** 2)

        p0 = jnp.array([185.0, 31.0])
        fwd = jax.jit(forces)
        jac = jax.jit(value_and_jacfwd(forces))  # one simulation carrying both tangents
        vjp = jax.jit(jax.value_and_grad(loss))
        timings = _common.time_interleaved({"forward": lambda: fwd(p0), "jacfwd": lambda: jac(p0), "grad": lambda: vjp(p0)},
                                           repeats=repeats, warmup=1)
        f, j = timings["forward"].median, timings["jacfwd"].median
        g = timings["grad"].median
        rows_grad.append([ref, _common.fmt_timing_ms(timings["forward"]), _common.fmt_timing_ms(timings["jacfwd"]), f"{j / f:.2f}",
                          "met" if j / f <= 1.5 else "not met", _common.fmt_timing_ms(timings["grad"]), f"{g / f:.2f}"])
        clean = np.asarray(simulate(truth))
        noisy = clean + 0.01 * clean.max() * np.random.default_rng(0).standard_normal(clean.size)
        data = ForceCurve(t, curve.depth_um, noisy)
        start = {"G": 148.0, "mu": 40.3, "gamma": 31.0}
        # A fresh model and residual function each time, so the first fit compiles (or reads the
        # persistent cache: KLU programs are cached, SuperLU's host callbacks are not); the
        # later fits of other data reuse the compiled residuals, as a diagnosis or a batch of
        # curves does.
        compiled = CompiledResiduals(IndentationModel(refinement=ref, max_depth_step=0.04).residuals(data, start), start,
                                     offset=np.zeros(clean.size))  # an (m,) offset from the start: no recompilation later
        t0 = time.perf_counter()
        res = fit_least_squares(compiled, start, ("G", "mu"))
        wall = time.perf_counter() - t0
        walls, iters = [], []
        for seed in range(1, fit_repeats + 1 if ref == refinements[0] else 2):
            other = clean + 0.01 * clean.max() * np.random.default_rng(seed).standard_normal(clean.size)
            again = compiled.with_offset(jnp.asarray(other - noisy))  # residuals against another noise draw
            t0 = time.perf_counter()
            iters.append(fit_least_squares(again, start, ("G", "mu")).iterations)
            walls.append(time.perf_counter() - t0)
        warm = float(np.median(walls))
        spread = f"{warm:.1f} ({min(walls):.1f}-{max(walls):.1f}; {len(walls)} fits)" if len(walls) > 1 else f"{warm:.1f} (1 fit)"
        rows_fit.append([ref, f"{wall:.1f}", res.iterations, f"{res.values['G']:.2f}", f"{res.values['mu']:.3f}",
                         "met" if wall <= 60.0 else "not met", spread, ", ".join(map(str, iters)),
                         "met" if warm <= 60.0 else "not met"])
        print(rows_grad[-1], rows_fit[-1], flush=True)
    return rows_grad, rows_fit


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="refinement 2 only, 3 repeats; print, do not write RESULTS.md")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--refinements", default="2,3", help="comma-separated mesh refinements (default 2,3)")
    args = parser.parse_args(argv)
    from jaxcell._config import enable_compilation_cache

    enable_compilation_cache()
    refinements = tuple(int(r) for r in args.refinements.split(","))
    refinements, repeats = ((2,), 3) if args.quick else (refinements, args.repeats)
    fit_repeats = 2 if args.quick else 5
    rows_grad, rows_fit = run(refinements, repeats, fit_repeats)
    info = _common.machine_info()
    body = [
        "## Gradients and fits (`benchmarks/bench_fit.py`)",
        "",
        _common.machine_markdown(info),
        f"- {repeats} timed repeats after 1 warm-up, interleaved; times in ms as median (min-max)",
        "- One indentation cycle: thesis flat punch, 1 um at 5.1 um/s and back, Maxwell (185 Pa, 31 Pa s), gamma 31, "
        "25 outputs, probe steps 0.04 um (exponential update)",
        "",
        "### Value and derivatives vs the forward run",
        "",
        _common.markdown_table(
            ["refinement", "forward", "value + Jacobian (jacfwd, G and mu)", "ratio", "goal <= 1.5", "value + gradient (reverse, checkpointed)", "ratio"],
            rows_grad,
        ),
        "",
        "Forward mode carries the two tangents through each step's implicit solve (the implicit function theorem at the "
        "converged state), so the Jacobian costs two extra linear solves per step, not extra Newton iterations.",
        "",
        "### Two-parameter fit of one cycle (Levenberg-Marquardt, wall time including compilation)",
        "",
        _common.markdown_table(["refinement", "wall (s)", "LM iterations", "G (Pa)", "mu (Pa s)", "goal <= 60 s",
                                "later fits, compiled: wall (s), median (min-max)", "their LM iterations", "goal <= 60 s (compiled)"], rows_fit),
        "",
        "The first fit includes tracing and compiling the simulation and its forward-mode Jacobian in this process (the "
        "persistent cache holds the KLU programs of refinement 2 from earlier runs, not SuperLU's host callbacks); the later "
        f"fits ({fit_repeats} at the first refinement, 1 at the next) fit other noise draws of the same cycle with the compiled residuals "
        "(`CompiledResiduals.with_offset`), each from (0.8 G, 1.3 mu). Each "
        "Levenberg-Marquardt trial point costs one simulation carrying both tangents.",
        "",
    ]
    text = "\n".join(body)
    print(text)
    if not args.quick:
        _common.update_results("bench_fit", text)


if __name__ == "__main__":
    main()
