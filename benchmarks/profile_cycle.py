"""Where the time of one indentation cycle goes.

One Table II cycle (flat punch, 1.5 um at 5.1 um/s and back; Maxwell 185 Pa / 31 Pa s,
gamma 31 pN/um; 30 output intervals, as ``jaxcell indent``), compiled, forward mode:

- the cycle's wall time (median of repeats after compilation, interleaved) and its counts
  (accepted and rejected steps, Newton iterations) for each Newton variant in ``VARIANTS``:
  the previous code's start (each step from the last state, a fresh tangent every
  iteration) beside the extrapolated start and the kept tangent;
- each piece of a step, jitted on its own at a state in contact (mid-downstroke), median of
  repeats: residual, tangent assembly, the linear solve with each solver (KLU analysing the
  pattern at every call, KLU refactorising on a symbolic analysis made once, SuperLU), the
  internal-variable update, the error estimate, the reactions, the inversion check;
- a split of the first variant's time, pieces x counts, and what is left over (loop
  overhead, line-search evaluations beyond one per iteration).

``python benchmarks/profile_cycle.py [--refinement 3] [--repeats 5]`` writes its section of
RESULTS.md (``--no-write`` prints only).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import _common  # noqa: E402


def _timed(fn, repeats):
    _common.block(fn())  # compile and warm
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        _common.block(fn())
        samples.append(time.perf_counter() - t0)
    return _common.Timing(tuple(samples))


#: the Newton variants timed side by side: (label, predictor, tangent_reuse)
VARIANTS = (
    ("previous step's state as the guess, fresh tangent each iteration", False, 0.0),
    ("extrapolated guess (the default)", True, 0.0),
    ("extrapolated guess, tangent kept while the residual falls 3x per iteration", True, 0.3),
)


def cycle_setup(refinement, max_depth_step=0.02, predictor=True, tangent_reuse=0.0):
    """The profiled cycle: (setup, program, times, run) with ``run()`` the compiled forward cycle."""
    import equinox as eqx
    import numpy as np

    from jaxcell.materials.viscoelastic import maxwell
    from jaxcell.problems.indentation import indent, indentation_problem, triangle_program

    setup = indentation_problem(maxwell(185.0, 31.0), tension=31.0, refinement=refinement)
    program = triangle_program(1.5, 5.1)
    times = np.linspace(0.0, 2.0 * 1.5 / 5.1, 31)

    from jaxcell.solvers import Newton

    @eqx.filter_jit
    def run(setup):
        return indent(setup, program, times, adjoint="forward", max_depth_step=max_depth_step, throw=False,
                      predictor=predictor, solver=Newton(tangent_reuse=tangent_reuse))

    return setup, program, times, lambda: run(setup)


def profile(refinement, repeats):
    import equinox as eqx
    import jax
    import jax.numpy as jnp
    import klujax
    import numpy as np

    from jaxcell.problems.static import Step
    from jaxcell.problems.transient import StepController, _error_norm, solve_transient
    from jaxcell.solvers import Newton
    from jaxcell.solvers.linear import KLU, SuperLU

    cycles = []
    for label, predictor, reuse in VARIANTS:
        setup, program, times, run = cycle_setup(refinement, predictor=predictor, tangent_reuse=reuse)
        t0 = time.perf_counter()
        res = _common.block(run())
        first = time.perf_counter() - t0
        cap = 0.02 / 5.1  # the counts: the same run through solve_transient, which reports Newton iterations
        sol = solve_transient(setup.problem, times, load=program, dt0=1e-3, controller=StepController(rtol=1e-3, dt_max=cap),
                              adjoint="forward", throw=False, predictor=predictor, solver=Newton(tangent_reuse=reuse))
        cycles.append(dict(label=label, first=first, run=run, res=res, steps=int(sol.accepted_steps),
                           rejected=int(sol.rejected_steps), iterations=int(sol.newton_iterations),
                           force=np.asarray(res.force_pN)))
    # the variants' wall times, interleaved round-robin so that slow phases of the machine hit all alike
    walls = _common.time_interleaved({c["label"]: c["run"] for c in cycles}, repeats=repeats, warmup=0)
    for c in cycles:
        c["cycle"] = walls[c["label"]]
    problem = setup.problem
    steps, rejected, iterations = cycles[0]["steps"], cycles[0]["rejected"], cycles[0]["iterations"]
    attempts = steps + rejected
    res = cycles[0]["res"]

    # a state in contact: the output nearest the deepest point's half
    k = int(np.argmin(np.abs(np.asarray(jax.vmap(program)(times)) - 0.75)))
    x = sol.x[k]
    dt = jnp.asarray(cap)
    h = problem.initial_history()
    args = Step(jnp.asarray(program(times[k])), dt, h, jnp.asarray(0.0))
    pattern = problem.pattern
    jit = eqx.filter_jit
    values = jit(lambda q, x, a: q.full_jacobian(x, a))(problem, x, args)
    r = jit(lambda q, x, a: q.full_residual(x, a))(problem, x, args)
    pattern = problem.pattern

    symbolic = klujax.analyze(pattern.rows, pattern.cols, pattern.n_dofs)
    numeric = klujax.factor(pattern.rows, pattern.cols, values, symbolic)
    refactor = jit(lambda pat, v, b: klujax.refactor_and_solve(pat.rows, pat.cols, v, b, numeric, symbolic)[0])
    with_factors = jit(lambda b: klujax.solve_with_numeric(numeric, b, symbolic))
    state = (problem, x, args)
    pieces = {
        "residual": (jit(lambda q, x, a: q.full_residual(x, a)), state),
        "tangent assembly": (jit(lambda q, x, a: q.full_jacobian(x, a)), state),
        "KLU: analyse + factor + solve": (jit(lambda pat, v, b: KLU().solve(pat, v, b)), (pattern, values, r)),
        "KLU: refactor + solve (symbolic reused)": (refactor, (pattern, values, r)),
        "KLU: solve with the factors": (with_factors, (r,)),
        "SuperLU: factor + solve (host)": (jit(lambda pat, v, b: SuperLU().solve(pat, v, b)), (pattern, values, r)),
        "internal-variable update": (jit(lambda q, x, a: q.updated_history(x, a)), state),
        "error estimate": (jit(lambda q, x, a, h1: _error_norm(q, x, a, h1, StepController())),
                           (*state, jit(lambda q, x, a: q.updated_history(x, a))(*state))),
        "reactions": (jit(lambda q, x, a: jax.grad(q.energy)(x, a)[q.dirichlet_dofs]), state),
        "inversion check (min det F)": (jit(lambda q, x: q.min_jacobian(x)), (problem, x)),
    }
    timings = {name: _timed(lambda f=f, a=a: f(*a), repeats=max(repeats, 21)) for name, (f, a) in pieces.items()}
    # per cycle: each Newton iteration assembles and solves once and evaluates the residual at
    # least once (line search); each attempted step evaluates the starting residual and, once
    # converged, the update (twice with the error estimate's second scheme), reactions and check
    per_cycle = {
        "residual": attempts + iterations,
        "tangent assembly": iterations,
        "KLU: analyse + factor + solve": iterations,
        "internal-variable update": attempts,
        "error estimate": attempts,
        "reactions": attempts,
        "inversion check (min det F)": attempts,
    }
    accounted = sum(timings[n].median * c for n, c in per_cycle.items())
    return dict(refinement=refinement, n_dofs=problem.n_dofs, nnz=pattern.nnz, cycles=cycles, first=cycles[0]["first"],
                cycle=cycles[0]["cycle"], steps=steps, rejected=rejected, iterations=iterations, timings=timings,
                per_cycle=per_cycle, accounted=accounted,
                peak=float(np.max(np.asarray(res.force_pN))))


def report(p):
    ms = lambda t: f"{1e3 * t.median:.3g} ({1e3 * t.min:.3g}-{1e3 * t.max:.3g})"  # noqa: E731
    base = p["cycles"][0]
    lines = [
        f"- Cycle: refinement {p['refinement']}, {p['n_dofs']} unknowns, {p['nnz']} nonzeros; peak force "
        f"{base['force'].max():.2f} pN; {base['cycle'].n} timed runs of each variant, interleaved, after compilation",
        "",
        "### The cycle, old and new Newton starts side by side",
        "",
        "| Newton | wall (s), median (min-max) | ratio to the first | first call (s) | accepted / rejected steps | "
        "Newton iterations | per attempted step | max force difference / peak |",
        "| :-- | --: | --: | --: | --: | --: | --: | --: |",
    ]
    for c in p["cycles"]:
        t = c["cycle"]
        diff = float(abs(c["force"] - base["force"]).max() / abs(base["force"]).max())
        lines.append(f"| {c['label']} | {t.median:.2f} ({t.min:.2f}-{t.max:.2f}) | {t.median / base['cycle'].median:.2f} | "
                     f"{c['first']:.1f} | {c['steps']} / {c['rejected']} | {c['iterations']} | "
                     f"{c['iterations'] / max(c['steps'] + c['rejected'], 1):.2f} | {diff:.1e} |")
    lines += [
        "",
        "The force differences come from the step sequences, which the error estimate chooses from states that agree "
        "to Newton's tolerance; on a fixed step sequence the variants agree to 1e-8 of the peak "
        "(`tests/test_transient.py`).",
        "",
        "### Where a Newton iteration's time goes (each piece jitted alone at a state in contact)",
        "",
        "| piece | ms per call, median (min-max) | calls per cycle (first variant) | s per cycle | share of the pieces' sum |",
        "| :-- | --: | --: | --: | --: |",
    ]
    accounted = p["accounted"]
    for name, t in p["timings"].items():
        n = p["per_cycle"].get(name)
        if n is None:
            lines.append(f"| {name} | {ms(t)} | (alternative) | | |")
        else:
            lines.append(f"| {name} | {ms(t)} | {n} | {t.median * n:.2f} | {100 * t.median * n / accounted:.0f}% |")
    lines += [
        "",
        f"The pieces add up to {accounted:.1f} s, {accounted / base['cycle'].median:.2f} times the first variant's wall time: "
        "a piece called alone pays the dispatch and the flattening of its arguments that the compiled loop does not, so "
        "read the shares, not the sums. Calls per cycle: one tangent and one solve per Newton iteration, one residual per "
        "iteration and per attempted step (more where the line search backtracks), the rest once per attempted step.",
    ]
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--refinement", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--quick", action="store_true", help="refinement 1, one repeat; prints, writes nothing")
    args = ap.parse_args(argv)
    if args.quick:
        args.refinement, args.repeats, args.no_write = 1, 1, True
    import jaxcell  # noqa: F401  (float64)

    p = profile(args.refinement, args.repeats)
    body = ["## Profile of one indentation cycle (`benchmarks/profile_cycle.py`)", "", _common.machine_markdown(_common.machine_info()),
            *report(p)]
    print("\n".join(body))
    if not args.no_write:
        _common.update_results("profile_cycle", "\n".join(body))


if __name__ == "__main__":
    main()
