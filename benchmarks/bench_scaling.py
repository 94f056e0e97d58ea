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
   off) with the probe step capped at 0.04 ... 0.005 um, so the march takes about 75 ... 600
   steps; the exponent of wall time against accepted steps (1 expected: each step is one
   Newton solve of the same size).
3. Gradient memory: the peak resident memory of a fresh process that computes the loss and
   its reverse-mode gradient (checkpointed time loop) with respect to G and mu, against the
   number of steps, beside the same process running the forward cycle only. The checkpointed
   loop keeps a fixed number of states (``checkpoints``), so the growth should be flat
   in the number of steps taken; the exponent of the gradient's extra memory is fitted.
"""

import argparse
import json
import os
import subprocess
import sys
import time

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


def _cycle_setup(step, refinement=2):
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
        setup, program, times = _cycle_setup(step)
        run = jax.jit(lambda s: indent(s, program, times, adjoint="forward", max_depth_step=step, max_steps=8192))
        res = run(setup)
        timing = _common.time_call(lambda: run(setup).force_pN, repeats=repeats, warmup=0)
        n.append(int(res.accepted_steps))
        t.append(timing.median)
        rows.append([step, n[-1], _common.fmt_timing_ms(timing), f"{1e3 * timing.median / n[-1]:.2f}"])
        print("steps", rows[-1], flush=True)
    return rows, _exponent(n, t)


def _memory_probe(step: float, mode: str) -> dict:
    """Run in a fresh process: the forward cycle or the loss and its gradient; report peak RSS."""
    import resource

    import equinox as eqx
    import jax
    import jax.numpy as jnp

    from jaxcell._config import enable_compilation_cache
    from jaxcell.materials import maxwell
    from jaxcell.problems.indentation import indent

    enable_compilation_cache()
    setup, program, times = _cycle_setup(step)
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss

    def loss(p):
        cell = eqx.tree_at(lambda s: s.problem.material, setup, maxwell(p[0], p[1]))
        res = indent(cell, program, times, adjoint="reverse", max_depth_step=step, max_steps=8192)
        return jnp.sum(res.force_pN**2), res.accepted_steps

    p0 = jnp.array([185.0, 31.0])
    start = time.perf_counter()
    if mode == "forward":
        value, n = jax.jit(loss)(p0)
    else:
        (value, n), g = jax.jit(jax.value_and_grad(loss, has_aux=True))(p0)
        jax.block_until_ready(g)
    wall = time.perf_counter() - start
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {"step_um": step, "mode": mode, "steps": int(n), "peak_rss_MiB": peak / 1024.0, "rss_before_MiB": base / 1024.0,
            "wall_s": wall}


def memory(depth_steps):
    rows, n, extra = [], [], []
    for step in depth_steps:
        out = {}
        for mode in ("forward", "gradient"):
            proc = subprocess.run([sys.executable, __file__, "--memory-probe", str(step), mode], capture_output=True, text=True,
                                  check=False)
            if proc.returncode != 0:
                raise RuntimeError(f"memory probe {step} {mode} failed: {proc.stderr.strip().splitlines()[-1:]}")
            out[mode] = json.loads(proc.stdout.strip().splitlines()[-1])
        f, g = out["forward"], out["gradient"]
        n.append(g["steps"])
        extra.append(max(g["peak_rss_MiB"] - f["peak_rss_MiB"], 1e-3))
        rows.append([step, g["steps"], f"{f['peak_rss_MiB']:.0f}", f"{g['peak_rss_MiB']:.0f}", f"{extra[-1]:.0f}",
                     f"{f['wall_s']:.1f}", f"{g['wall_s']:.1f}"])
        print("memory", rows[-1], flush=True)
    return rows, _exponent(n, extra)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer sizes and repeats; print, do not write RESULTS.md")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--memory-probe", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.memory_probe:
        print(json.dumps(_memory_probe(float(args.memory_probe[0]), args.memory_probe[1])))
        return 0
    from jaxcell._config import enable_compilation_cache

    enable_compilation_cache()
    if args.quick:
        refinements, depth_steps, mem_steps, repeats = (2, 3), (0.04, 0.02), (0.04, 0.02), 2
    else:
        refinements, depth_steps, mem_steps, repeats = (2, 3, 4, 5), (0.04, 0.02, 0.01, 0.005), (0.04, 0.02, 0.01, 0.005), args.repeats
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
        "### Gradient memory against time steps (reverse mode, checkpointed loop; fresh process each)",
        "",
        _common.markdown_table(["probe step cap (um)", "steps", "forward peak RSS (MiB)", "value+gradient peak RSS (MiB)",
                                "gradient's extra (MiB)", "forward wall (s)", "gradient wall (s)"], rows_m),
        "",
        "Peak RSS includes the compiler's memory, the same in both columns; wall times include compilation.",
        "",
        "### Fitted exponents",
        "",
        _common.markdown_table(["quantity", "exponent", "goal", "met"], [
            ["time of a Newton iteration against unknowns n", f"{b_n:.2f}", "at most 1.5 (a 2-D sparse direct solve)", "met" if b_n <= 1.5 else "not met"],
            ["time of a cycle against its steps", f"{b_s:.2f}", "1 within 0.15 (linear)", "met" if abs(b_s - 1.0) <= 0.15 else "not met"],
            ["gradient's extra memory against steps", f"{b_m:.2f}", "below 0.25 (bounded: checkpointed)", "met" if b_m < 0.25 else "not met"],
        ]),
        "",
    ])
    print(body)
    if not args.quick:
        _common.update_results("bench_scaling", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
