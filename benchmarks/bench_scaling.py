"""How jaxcell's cost grows: with the number of unknowns, with the number of time steps, and
the memory of a gradient against the number of time steps.

    python benchmarks/bench_scaling.py            # rewrites its section of RESULTS.md (~10 min)
    python benchmarks/bench_scaling.py --quick    # fewer sizes and repeats, prints only

1. Unknowns: the neo-Hookean sphere between plates solved to two loads (the static Newton
   solve, default linear solver) at refinements 2-5; the exponent b of the time per Newton
   iteration ~ n^b is fitted by least squares on log-log (the number of iterations and
   sub-steps varies with the mesh, so it is divided out). Sparse direct solves of 2-D problems grow like n^1.5 at worst (nested
   dissection); assembly like n.
2. Time steps: one indentation cycle (Table IV case 1, refinement 2, forward sensitivities
   off) with the probe step capped at 0.04 ... 0.005 um, so the march takes about 150 ... 400
   steps; the exponent of wall time against accepted steps (1 if every step cost the same;
   smaller steps start Newton closer to the solution and need fewer iterations).
3. Gradient memory: XLA's buffer memory of the compiled loss and its reverse-mode gradient
   (checkpointed time loop) with respect to G and mu, beside the forward cycle alone, against
   ``max_steps``, the bound that sizes the loop (any number of steps up to it runs in the same
   buffers). With a fixed number of checkpoints the memory should not grow; the exponents are
   fitted.
"""

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import _common  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))


def _exponent(x, y) -> float:
    import numpy as np

    return float(np.polyfit(np.log(np.asarray(x, float)), np.log(np.asarray(y, float)), 1)[0])


def unknowns(refinements, repeats):
    import jax.numpy as jnp

    from jaxcell.materials import NeoHookean
    from jaxcell.problems.compression import plate_compression_problem
    from jaxcell.problems.static import solve_static

    rows, n, t = [], [], []
    for ref in refinements:
        problem = plate_compression_problem(4.0, NeoHookean(G=100.0), tension=31.0, max_approach=1.6, refinement=ref)
        loads = jnp.asarray([0.25, 0.5])
        sol = solve_static(problem, loads)
        iterations = int(jnp.sum(sol.iterations))
        timing = _common.time_call(lambda: solve_static(problem, loads).x, repeats=repeats, warmup=0)
        n.append(problem.n_dofs)
        t.append(timing.median / iterations)
        rows.append([ref, problem.n_dofs, int(jnp.sum(sol.steps)), iterations, _common.fmt_timing_ms(timing),
                     f"{1e3 * timing.median / iterations:.2f}"])
        print("unknowns", rows[-1], flush=True)
    return rows, _exponent(n, t)


def _cycle_setup(refinement=2):
    import numpy as np

    from jaxcell.materials import maxwell
    from jaxcell.problems.indentation import indentation_problem, triangle_program

    setup = indentation_problem(maxwell(185.0, 31.0), tension=31.0, refinement=refinement)
    return setup, triangle_program(1.0, 5.1), np.linspace(0.0, 2.0 / 5.1, 21)


def steps(depth_steps, repeats):
    import jax

    from jaxcell.problems.indentation import indent

    rows, n, t = [], [], []
    for step in depth_steps:
        setup, program, times = _cycle_setup()
        run = jax.jit(lambda s: indent(s, program, times, adjoint="forward", max_depth_step=step, max_steps=8192))
        res = run(setup)
        timing = _common.time_call(lambda: run(setup).force_pN, repeats=repeats, warmup=0)
        n.append(int(res.accepted_steps))
        t.append(timing.median)
        rows.append([step, n[-1], _common.fmt_timing_ms(timing), f"{1e3 * timing.median / n[-1]:.2f}"])
        print("steps", rows[-1], flush=True)
    return rows, _exponent(n, t)


def memory(max_steps_list):
    """XLA's buffer memory (``memory_analysis``: arguments, outputs and temporaries) of the
    compiled forward cycle and of its value and reverse-mode gradient, against ``max_steps``
    (the bound that sizes the loop's buffers; any number of steps up to it runs in the same
    buffers), with equinox's default checkpoints and with 32."""
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    from jaxcell.materials import maxwell
    from jaxcell.problems.indentation import indent

    setup, program, times = _cycle_setup()
    p0 = jnp.array([185.0, 31.0])

    def mib(fn):
        m = jax.jit(fn).lower(p0).compile().memory_analysis()
        return (m.temp_size_in_bytes + m.argument_size_in_bytes + m.output_size_in_bytes) / 2**20

    rows, per_mode = [], {"forward": [], "gradient": [], "gradient-32": []}
    for max_steps in max_steps_list:
        def loss(p, checkpoints=None, adjoint="reverse"):
            cell = eqx.tree_at(lambda s: s.problem.material, setup, maxwell(p[0], p[1]))
            res = indent(cell, program, times, adjoint=adjoint, max_depth_step=0.04, max_steps=max_steps, checkpoints=checkpoints)
            return jnp.sum(res.force_pN**2)

        per_mode["forward"].append(mib(lambda p: loss(p, adjoint="forward")))
        per_mode["gradient"].append(mib(jax.value_and_grad(loss)))
        per_mode["gradient-32"].append(mib(jax.value_and_grad(lambda p: loss(p, checkpoints=32))))
        rows.append([max_steps, *(f"{v[-1]:.2f}" for v in per_mode.values())])
        print("memory", rows[-1], flush=True)
    return rows, {m: _exponent(max_steps_list, v) for m, v in per_mode.items()}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer sizes and repeats; print, do not write RESULTS.md")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    from jaxcell._config import enable_compilation_cache

    enable_compilation_cache()
    if args.quick:
        refinements, depth_steps, mem_steps, repeats = (2, 3), (0.04, 0.02), (512, 2048), 2
    else:
        refinements, depth_steps, mem_steps, repeats = (2, 3, 4, 5), (0.04, 0.02, 0.01, 0.005), (512, 2048, 8192), args.repeats
    rows_n, b_n = unknowns(refinements, repeats)
    rows_s, b_s = steps(depth_steps, repeats)
    rows_m, b_m = memory(mem_steps)
    info = _common.machine_info()
    body = "\n".join([
        "## Cost scaling (`benchmarks/bench_scaling.py`)",
        "",
        _common.machine_markdown(info),
        f"- {repeats} timed repeats after a warm-up; times in ms as median (min-max)",
        "",
        "### With unknowns: sphere between plates (neo-Hookean, tension 31), loads 0.25 and 0.5 of 1.6 um",
        "",
        _common.markdown_table(["refinement", "unknowns", "load sub-steps", "Newton iterations", "whole solve",
                                "per Newton iteration (ms)"], rows_n),
        "",
        "### With time steps: one indentation cycle (Table IV case 1, refinement 2, 1 um at 5.1 um/s and back)",
        "",
        _common.markdown_table(["probe step cap (um)", "accepted steps", "cycle", "per step (ms)"], rows_s),
        "",
        "### Gradient memory against the number of steps (XLA buffers of the compiled program, MiB)",
        "",
        _common.markdown_table(["max_steps (the loop's bound)", "forward cycle", "value + gradient, default checkpoints",
                                "value + gradient, 32 checkpoints"], rows_m),
        "",
        "One compiled program runs any number of steps up to `max_steps` in the same buffers (the cycle above takes "
        "150-400 steps), so memory is set by the bound and the checkpoints, not by the steps taken. XLA's "
        "`memory_analysis` counts arguments, outputs and temporaries; the sparse factorisations (host callbacks) are "
        "transient and not included.",
        "",
        "### Fitted exponents",
        "",
        _common.markdown_table(["quantity", "exponent", "goal", "met"], [
            ["time of a Newton iteration against unknowns n", f"{b_n:.2f}", "at most 1.5 (a 2-D sparse direct solve)", "met" if b_n <= 1.5 else "not met"],
            ["time of a cycle against its steps", f"{b_s:.2f}", "none set (1 if every step cost the same)", "n/a"],
            ["gradient's memory against max_steps, 32 checkpoints", f"{b_m['gradient-32']:.2f}", "below 0.25 (bounded)",
             "met" if b_m["gradient-32"] < 0.25 else "not met"],
            ["gradient's memory against max_steps, default checkpoints", f"{b_m['gradient']:.2f}", "none set (reported)", "n/a"],
            ["forward run's memory against max_steps", f"{b_m['forward']:.2f}", "none set (reported)", "n/a"],
        ]),
        "",
    ])
    print(body)
    if not args.quick:
        _common.update_results("bench_scaling", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
