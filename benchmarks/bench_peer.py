"""jaxcell side by side with a peer implementation on scikit-fem: the same neo-Hookean sphere
compressed between rigid plates, the same discrete problem solved by both, forces compared
at every load step, wall time per converged load step, and jaxcell's gradient of the final
force with respect to the shear modulus (which the peer, without autodiff, can only get by
finite differences).

Problem: ``plate_compression_problem(4.0, NeoHookean(G=100.0), tension=0.0, max_approach=1.6,
refinement=r)`` (R = 4 um, incompressible, plates approaching by 1.6 um in total), solved at
the loads 0.2, 0.4, ..., 1.0 (five requested load steps, each continued from the previous one).

jaxcell: ``solve_static`` and the plate force, jitted together, the problem passed as an
argument; timed after its first call (compile time = first call - steady-state median, no
persistent cache in this process). Peer: ``benchmarks/peers/skfem_compression.py`` (skfem
``MeshQuad2`` from jaxcell's nodes and elements, ``ElementVector(ElementQuad2)`` + a
discontinuous P1 pressure, 3x3 Gauss, hand-written neo-Hookean residual and tangent assembled
with skfem forms, numpy node-based contact penalty, the same Newton / line search / cut-back
continuation, ``scipy.sparse.linalg.splu``); its set-up (mesh, bases) is timed separately.
Both run round-robin (``time_interleaved``), median (min-max) of the repeats.

Viscoelastic relaxation (skipped with ``--no-relaxation``): the same plates and mesh with a
small-strain standard solid ``standard_solid(50, 50, 50, finite_strain=False)`` (G1 = G2 = 50
Pa, tau = 1 s, backward Euler), the plates ramped to D = 1.6 um over 0.5 s and held to 4 s,
``solve_transient`` with fixed steps dt = 0.125 s (``StepController(adaptive=False,
dt_max=dt)``, ``adjoint="forward"``), the force at every step; the peer
``benchmarks/peers/skfem_relaxation.py`` adds the hand-written incremental potential, its
tangent and the per-quadrature-point internal-variable update to the elastic peer and steps
time the same way. Timed per converged time step (jaxcell after compilation).

    python benchmarks/bench_peer.py            # full run (refinements 2 3 4), writes RESULTS.md
    python benchmarks/bench_peer.py --quick    # smoke run (refinement 2, 3 repeats); prints only
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.dirname(HERE))

import _common  # noqa: E402

SECTION = "peer"
GOAL = 3.0
AGREEMENT = 5e-3  # forces must agree within 0.5 %
RADIUS, G, MAX_APPROACH = 4.0, 100.0, 1.6
# relaxation: small-strain standard solid, ramp to MAX_APPROACH over RAMP s, hold to T_END s
SLS = {"G1": 50.0, "G2": 50.0, "mu2": 50.0}  # Pa, Pa, Pa s: tau = mu2 / G2 = 1 s
SCHEME = "backward_euler"
DT, RAMP, T_END = 0.125, 0.5, 4.0  # s


def make_problem(refinement: int):
    from jaxcell import NeoHookean, plate_compression_problem

    return plate_compression_problem(RADIUS, NeoHookean(G=G), tension=0.0, max_approach=MAX_APPROACH,
                                     refinement=refinement)


def jitted():
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    from jaxcell import solve_static

    def forces(problem, loads):
        sol = solve_static(problem, loads)
        f = jax.vmap(lambda x, l: problem.contact_forces(x, l)[1])(sol.x, loads)
        return f, sol.x, sol.iterations, sol.steps

    @eqx.filter_jit
    def run(problem, loads):
        return forces(problem, loads)

    def final_force(G_value, problem, loads):
        problem = eqx.tree_at(lambda p: p.material.G, problem, G_value)
        return forces(problem, loads)[0][-1]

    grad = eqx.filter_jit(jax.value_and_grad(final_force))
    return run, grad, jnp


def bench_size(refinement: int, n_loads: int, repeats: int, warmup: int, with_grad: bool) -> dict:
    import numpy as np

    from benchmarks.peers.skfem_compression import SkfemPlateCompression

    run, grad, jnp = jitted()
    problem = make_problem(refinement)
    loads_np = np.linspace(1.0 / n_loads, 1.0, n_loads)
    loads = jnp.asarray(loads_np)
    n_el = int(problem.elements.shape[0])

    t0 = time.perf_counter()
    peer = SkfemPlateCompression(np.asarray(problem.reference_nodes), np.asarray(problem.elements),
                                 G=G, radius=RADIUS, max_approach=MAX_APPROACH)
    t_setup = time.perf_counter() - t0
    if not np.isclose(peer.contact_stiffness, float(problem.contact_stiffness), rtol=1e-12):
        raise RuntimeError("peer and jaxcell contact stiffnesses differ")

    t_first, (f_jc, x_jc, it_jc, st_jc) = _common.time_once(lambda: run(problem, loads))
    res = peer.solve(loads_np, keep_states=True)
    f_jc, x_jc = np.asarray(f_jc), np.asarray(x_jc)
    rel = np.abs(res.force_pN - f_jc) / np.abs(f_jc)
    du = np.abs(res.x[:, : 2 * problem.n_nodes] - x_jc[:, : 2 * problem.n_nodes]).max()

    def peer_solve():
        peer.solve(loads_np)

    timings = _common.time_interleaved({"jaxcell": lambda: run(problem, loads), "peer": peer_solve},
                                       repeats=repeats, warmup=warmup)
    paired = statistics.median(p / j for p, j in zip(timings["peer"].samples, timings["jaxcell"].samples))
    split = peer.solve(loads_np).timings

    out = {
        "refinement": refinement,
        "n_dofs": int(problem.n_dofs),
        "n_elements": n_el,
        "n_loads": n_loads,
        "loads": loads_np,
        "force_jaxcell": f_jc,
        "force_peer": res.force_pN,
        "max_rel_force": float(rel.max()),
        "max_abs_u": float(du),
        "iterations_jaxcell": np.asarray(it_jc),
        "iterations_peer": res.iterations,
        "steps_jaxcell": np.asarray(st_jc),
        "steps_peer": res.steps,
        "first_call": t_first,
        "peer_setup": t_setup,
        "timings": timings,
        "paired_ratio": paired,
        "peer_split": split,
    }
    out["compile"] = t_first - timings["jaxcell"].median

    if with_grad:
        G0 = jnp.asarray(G)
        t_g_first, (value, dFdG) = _common.time_once(lambda: grad(G0, problem, loads))
        t_grad = _common.time_call(lambda: grad(G0, problem, loads), repeats=repeats, warmup=0)
        # the peer's derivative: central differences, contact stiffness held at jaxcell's value
        h = 1e-4 * G
        hi, lo = (
            SkfemPlateCompression(np.asarray(problem.reference_nodes), np.asarray(problem.elements), G=G_value,
                                  radius=RADIUS, max_approach=MAX_APPROACH, contact_stiffness=peer.contact_stiffness)
            for G_value in (G + h, G - h)
        )
        t0 = time.perf_counter()
        f_hi, f_lo = hi.solve(loads_np).force_pN[-1], lo.solve(loads_np).force_pN[-1]
        t_fd = time.perf_counter() - t0
        out.update(
            grad_value=float(value),
            grad=float(dFdG),
            grad_fd_peer=float((f_hi - f_lo) / (2.0 * h)),
            grad_first=t_g_first,
            grad_timing=t_grad,
            grad_compile=t_g_first - t_grad.median,
            grad_fd_time=t_fd,
        )
    return out


def relaxation_problem(refinement: int):
    from jaxcell import plate_compression_problem
    from jaxcell.materials import standard_solid

    material = standard_solid(SLS["G1"], SLS["G2"], SLS["mu2"], finite_strain=False, scheme=SCHEME)
    return plate_compression_problem(RADIUS, material, tension=0.0, max_approach=MAX_APPROACH, refinement=refinement)


def relaxation_times(t_end: float = T_END):
    import numpy as np

    n = round(t_end / DT)
    return DT * np.arange(1, n + 1)


def jitted_relaxation():
    import equinox as eqx
    import jax

    from jaxcell.problems.transient import StepController, solve_transient

    controller = StepController(adaptive=False, dt_max=DT)

    @eqx.filter_jit
    def run(problem, ts, program):
        sol = solve_transient(problem, ts, load=program, dt0=DT, controller=controller, adjoint="forward")
        f = jax.vmap(lambda x, l: problem.contact_forces(x, l)[1])(sol.x, program(ts))
        return f, sol.x, sol.accepted_steps, sol.rejected_steps, sol.newton_iterations

    return run


def bench_relaxation(refinement: int, repeats: int, warmup: int, t_end: float = T_END) -> dict:
    import jax.numpy as jnp
    import numpy as np

    from benchmarks.peers.skfem_relaxation import peer_from_jaxcell
    from jaxcell.problems.transient import LoadProgram

    run = jitted_relaxation()
    problem = relaxation_problem(refinement)
    program = LoadProgram.ramp_hold(1.0, RAMP)
    ts_np = relaxation_times(t_end)
    ts = jnp.asarray(ts_np)
    knots, values = np.asarray(program.times), np.asarray(program.values)

    t0 = time.perf_counter()
    peer = peer_from_jaxcell(problem, radius=RADIUS, max_approach=MAX_APPROACH)
    t_setup = time.perf_counter() - t0
    if not np.isclose(peer.contact_stiffness, float(problem.contact_stiffness), rtol=1e-12):
        raise RuntimeError("peer and jaxcell contact stiffnesses differ")
    if not np.isclose(peer.tolerance, float(problem.residual_tolerance()), rtol=1e-12):
        raise RuntimeError("peer and jaxcell Newton tolerances differ")

    def peer_relax(keep_states=False):
        return peer.relax(ts_np, knots, values, dt0=DT, dt_max=DT, keep_states=keep_states)

    t_first, (f_jc, x_jc, acc_jc, rej_jc, it_jc) = _common.time_once(lambda: run(problem, ts, program))
    res = peer_relax(keep_states=True)
    f_jc, x_jc = np.asarray(f_jc), np.asarray(x_jc)
    if res.accepted_steps != int(acc_jc) or res.rejected_steps != int(rej_jc):
        raise RuntimeError("peer and jaxcell took different time steps")
    n_u = 2 * problem.n_nodes
    rel = np.abs(res.force_pN - f_jc) / np.abs(f_jc)
    du = np.abs(res.x[:, :n_u] - x_jc[:, :n_u]).max()

    timings = _common.time_interleaved({"jaxcell": lambda: run(problem, ts, program), "peer": peer_relax},
                                       repeats=repeats, warmup=warmup)
    paired = statistics.median(p / j for p, j in zip(timings["peer"].samples, timings["jaxcell"].samples))
    split = peer_relax().timings
    return {
        "refinement": refinement,
        "n_dofs": int(problem.n_dofs),
        "n_elements": int(problem.elements.shape[0]),
        "ts": ts_np,
        "force_jaxcell": f_jc,
        "force_peer": res.force_pN,
        "max_rel_force": float(rel.max()),
        "max_abs_u": float(du),
        "steps": int(acc_jc),
        "rejected": int(rej_jc),
        "iterations_jaxcell": int(it_jc),
        "iterations_peer": int(res.newton_iterations),
        "first_call": t_first,
        "compile": t_first - timings["jaxcell"].median,
        "peer_setup": t_setup,
        "timings": timings,
        "paired_ratio": paired,
        "peer_split": split,
    }


def render_relaxation(relax) -> list:
    from _common import markdown_table

    r0 = relax[0]
    n_ramp = round(RAMP / DT)
    out = [
        "",
        "### Viscoelastic relaxation: plates ramped and held on a small-strain standard solid",
        "",
        (f"- Problem: `plate_compression_problem({RADIUS}, standard_solid({SLS['G1']:g}, {SLS['G2']:g}, "
        f"{SLS['mu2']:g}, finite_strain=False), tension=0.0, max_approach={MAX_APPROACH}, refinement=r)`: "
        f"long-term spring G1 = {SLS['G1']:g} Pa plus a Maxwell branch G2 = {SLS['G2']:g} Pa, mu2 = {SLS['mu2']:g} Pa s "
        f"(tau = {SLS['mu2'] / SLS['G2']:g} s), a law linear in the Green-Lagrange strain (hereditary integral in the "
        f"reference configuration), incompressible; `{SCHEME}` update of the per-quadrature-point viscous strain"),
        (f"- Load: `LoadProgram.ramp_hold(1.0, {RAMP:g})`: the plates approach by D = {MAX_APPROACH} um over "
        f"{RAMP:g} s ({n_ramp} steps) and are held to t = {r0['ts'][-1]:g} s; `solve_transient(..., dt0={DT:g}, "
        f"controller=StepController(adaptive=False, dt_max={DT:g}), adjoint=\"forward\")`: {r0['steps']} fixed "
        "steps, each one Newton solve from the previous state, the force saved at every step"),
        ("- Peer: `benchmarks/peers/skfem_relaxation.py` (`SkfemPlateRelaxation`, a subclass of the elastic peer): "
        "the incremental potential G1 |dev E|^2 + K1 |dev E - A|^2 (K1 = 1 / (1/G2 + dt/mu2)), its stress and "
        "tangent chained from E to F by hand and assembled with the same skfem forms, the internal variable A "
        "stored and updated at the 3x3 Gauss points in numpy, the same instantaneous response, step sequence "
        "(landing on the output times, cut-back, growth) and Newton"),
        "",
    ]
    rows = []
    for s in relax:
        f_j, f_p = s["force_jaxcell"], s["force_peer"]
        peak = int(f_j.argmax())
        rows.append([
            s["refinement"], s["n_dofs"], f"{s['steps']} / {s['rejected']}",
            f"{s['iterations_jaxcell']} / {s['iterations_peer']}",
            f"{f_j[peak]:.6f} / {f_p[peak]:.6f}", f"{f_j[-1]:.6f} / {f_p[-1]:.6f}",
            f"{f_j[-1] / f_j[peak]:.4f}",
            f"{s['max_rel_force']:.1e}", f"{s['max_abs_u']:.1e}",
            "yes" if s["max_rel_force"] <= AGREEMENT else "**no**",
        ])
    out.append(markdown_table(
        ["refinement", "unknowns", "time steps accepted / rejected", "Newton iterations jaxcell / peer",
         "peak force (end of ramp) jaxcell / peer (pN)", f"force at t = {r0['ts'][-1]:g} s jaxcell / peer (pN)",
         "relaxed / peak", "max rel. force difference (all steps)", "max abs. displacement difference (um)",
         "within 0.5 %"], rows))
    out += [""]
    rows = []
    for s in relax:
        rows.append(_timing_row(s, s["steps"], s["iterations_jaxcell"], s["iterations_peer"]))
    out.append(markdown_table(
        ["refinement", "unknowns", "jaxcell per time step", "peer per time step", "ratio peer / jaxcell",
         "paired ratio", f"goal >= {GOAL:g}x", "per Newton iteration jaxcell / peer", "peer % assembly / % splu",
         "ratio bound: peer / its splu", "jaxcell compile (once)", "peer set-up (once)"], rows))
    met = [s["refinement"] for s in relax if s["timings"]["peer"].median / s["timings"]["jaxcell"].median >= GOAL]
    missed = [s["refinement"] for s in relax if s["refinement"] not in met]
    out += [
        "",
        ("per time step = the whole run (instantaneous response, all time steps, internal-variable updates, the "
        "forces) / the number of converged time steps; the other columns as in the elastic table above."),
        "",
        (f"**3x goal (relaxation): met at refinement(s) {', '.join(map(str, met)) or 'none'}"
         + (f"; not met at {', '.join(map(str, missed))}" if missed else "") + "** (after compilation)."),
    ]
    return out


def render(sizes, info, args, relax=None) -> str:
    from _common import fmt_ms, fmt_timing_ms, markdown_table

    n_loads = sizes[0]["n_loads"]
    loads = ", ".join(f"{v:.2g}" for v in sizes[0]["loads"])
    out = [
        "## jaxcell vs a scikit-fem peer: plates compressing a neo-Hookean sphere (`benchmarks/bench_peer.py`)",
        "",
        _common.machine_markdown(info),
        f"- scikit-fem {_common.package_version('scikit-fem')}",
        (f"- {'quick' if args.quick else 'full'} run: refinements {', '.join(str(s['refinement']) for s in sizes)}; "
        f"{args.repeats} timed repeats after {args.warmup} warm-up, jaxcell and the peer interleaved round-robin; "
        "times in ms as median (min-max)"),
        (f"- Problem: `plate_compression_problem({RADIUS}, NeoHookean(G={G}), tension=0.0, max_approach={MAX_APPROACH}, "
        f"refinement=r)` (incompressible, node-based penalty contact), {n_loads} requested load steps at loads {loads} "
        "(each continued from the previous one; the peer takes the same sub-steps and Newton iterations)"),
        ("- Peer: `benchmarks/peers/skfem_compression.py`: skfem `MeshQuad2` from jaxcell's nodes and Q9 elements, "
        "`ElementVector(ElementQuad2)` + discontinuous P1 pressure (1, xi, eta), 3x3 Gauss; the axisymmetric mixed "
        "neo-Hookean residual and tangent written by hand and assembled with skfem `LinearForm`/`BilinearForm`; "
        "contact penalty in numpy at the same surface nodes with the same tributary areas; the same Newton, line "
        "search, convergence test and cut-back continuation; `scipy.sparse.linalg.splu` (SuperLU, COLAMD) of the "
        "same matrix layout as jaxcell's SuperLU path"),
        "",
        "### Agreement",
        "",
    ]
    rows = []
    for s in sizes:
        rows.append([
            s["refinement"], s["n_dofs"], s["n_elements"],
            f"{int(s['iterations_jaxcell'].sum())} / {int(s['iterations_peer'].sum())}",
            f"{int(s['steps_jaxcell'].sum())} / {int(s['steps_peer'].sum())}",
            f"{s['force_jaxcell'][-1]:.6f}", f"{s['force_peer'][-1]:.6f}",
            f"{s['max_rel_force']:.1e}", f"{s['max_abs_u']:.1e}",
            "yes" if s["max_rel_force"] <= AGREEMENT else "**no**",
        ])
    out.append(markdown_table(
        ["refinement", "unknowns", "elements", "Newton iterations jaxcell / peer", "sub-steps jaxcell / peer",
         f"force at D = {MAX_APPROACH} um, jaxcell (pN)", "peer (pN)", "max rel. force difference (all steps)",
         "max abs. displacement difference (um)", "within 0.5 %"], rows))
    out += ["", "### Wall time per converged load step", ""]
    rows = []
    for s in sizes:
        rows.append(_timing_row(s, s["n_loads"], int(s["iterations_jaxcell"].sum()), int(s["iterations_peer"].sum())))
    out.append(markdown_table(
        ["refinement", "unknowns", "jaxcell per load step", "peer per load step", "ratio peer / jaxcell",
         "paired ratio", f"goal >= {GOAL:g}x", "per Newton iteration jaxcell / peer", "peer % assembly / % splu",
         "ratio bound: peer / its splu",
         "jaxcell compile (once)", "peer set-up (once)"], rows))
    out += [
        "",
        ("per load step = the whole solve (all requested loads, with the force) / the number of load steps; ratio = "
        "median peer / median jaxcell (the goal is judged on it); paired ratio = median over rounds of the two timed "
        "back to back; ratio bound = the peer's whole solve over its splu factorisations and solves alone, the ratio "
        "jaxcell would reach if everything but its own factorisation of the same matrix (same SuperLU, same layout) "
        "took no time; jaxcell compile = first call - steady median, paid once per mesh size and process (the "
        "persistent compilation cache can skip most of it for KLU programs); peer set-up = skfem mesh and bases."),
    ]
    met = [s["refinement"] for s in sizes if s["timings"]["peer"].median / s["timings"]["jaxcell"].median >= GOAL]
    missed = [s["refinement"] for s in sizes if s["refinement"] not in met]
    verdict = (f"**3x goal: met at refinement(s) {', '.join(map(str, met)) or 'none'}"
               + (f"; not met at {', '.join(map(str, missed))}" if missed else "") + "** (after compilation).")
    out += ["", verdict]
    if "grad" in sizes[0]:
        out += ["", "### Gradient of the final force with respect to G (jaxcell only)", ""]
        rows = []
        for s in sizes:
            tg = s["grad_timing"]
            rows.append([
                s["refinement"], f"{s['grad']:.6f}", f"{s['grad_fd_peer']:.6f}",
                f"{abs(s['grad'] - s['grad_fd_peer']) / abs(s['grad_fd_peer']):.1e}",
                f"{s['grad_value'] / G:.6f}",
                fmt_timing_ms(tg), f"{tg.median / s['timings']['jaxcell'].median:.2f}",
                f"{s['grad_compile']:.1f} s", f"{fmt_ms(s['grad_fd_time'])}",
            ])
        out.append(markdown_table(
            ["refinement", "dF/dG jaxcell `jax.grad` (pN/Pa)", "central difference of the peer (pN/Pa)",
             "rel. difference", "F / G (pN/Pa)", "jaxcell value+grad (ms)", "/ jaxcell forward solve",
             "its compile (once)", "peer central difference, 2 solves (ms)"], rows))
        out += [
            "",
            ("`jax.value_and_grad` of the force at the last load through `solve_static` (implicit function theorem at "
            "each converged load: one extra transposed sparse solve, Newton is not unrolled), with the contact "
            "stiffness held fixed; the peer's central difference (step 1e-4 G, the same contact stiffness) needs two "
            "more full solves per parameter."),
        ]
    if relax:
        out += render_relaxation(relax)
    return "\n".join(out)


def _timing_row(s, n, it_j, it_p) -> list:
    """One row of a wall-time table: per step (``n`` steps), the ratio and its goal, per Newton
    iteration (``it_j``, ``it_p`` in all), where the peer's time goes, the compile and set-up."""
    from _common import fmt_ms, fmt_timing_ms

    t, sp = s["timings"], s["peer_split"]
    ratio = t["peer"].median / t["jaxcell"].median
    return [
        s["refinement"], s["n_dofs"],
        fmt_timing_ms(_scaled(t["jaxcell"], 1.0 / n)), fmt_timing_ms(_scaled(t["peer"], 1.0 / n)),
        f"{ratio:.2f}", f"{s['paired_ratio']:.2f}", "met" if ratio >= GOAL else "not met",
        f"{fmt_ms(t['jaxcell'].median / it_j)} / {fmt_ms(t['peer'].median / it_p)}",
        f"{100 * sp['assembly'] / sp['total']:.0f} / {100 * sp['solve'] / sp['total']:.0f}",
        f"{sp['total'] / sp['solve']:.1f}",
        f"{s['compile']:.1f} s", _common.fmt_seconds(s["peer_setup"]),
    ]


def _print_size(s, n, unit) -> None:
    """One progress line: the agreement and the time per ``unit`` (``n`` of them) of both codes."""
    t = s["timings"]
    print(
        f"  {s['n_dofs']} unknowns, {n} {unit}s: max rel. force difference {s['max_rel_force']:.2e} "
        f"(max |du| {s['max_abs_u']:.1e} um); per {unit} jaxcell {_common.fmt_timing_ms(_scaled(t['jaxcell'], 1 / n))} ms, "
        f"peer {_common.fmt_timing_ms(_scaled(t['peer'], 1 / n))} ms, ratio {t['peer'].median / t['jaxcell'].median:.2f}",
        flush=True,
    )


def _scaled(t, factor):
    return _common.Timing(tuple(v * factor for v in t.samples))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="smoke run: refinement 2, 3 repeats; prints only unless --write")
    ap.add_argument("--refinements", type=int, nargs="+", help="default 2 3 4 (quick: 2)")
    ap.add_argument("--repeats", type=int, help="timed repeats per solver (default 7, quick 3)")
    ap.add_argument("--warmup", type=int, default=1, help="untimed rounds before timing")
    ap.add_argument("--loads", type=int, default=5, help="number of requested load steps (default 5)")
    ap.add_argument("--no-grad", action="store_true", help="skip the gradient timing")
    ap.add_argument("--no-relaxation", action="store_true", help="skip the viscoelastic relaxation comparison")
    ap.add_argument("--write", action=argparse.BooleanOptionalAction, default=None, help="write RESULTS.md (default: yes, except with --quick)")
    ap.add_argument("--results", default=_common.RESULTS_PATH, help="results file (default benchmarks/RESULTS.md)")
    args = ap.parse_args(argv)
    args.refinements = args.refinements or ([2] if args.quick else [2, 3, 4])
    args.repeats = args.repeats or (3 if args.quick else 7)
    write = (not args.quick) if args.write is None else args.write

    import jaxcell  # noqa: F401  (float64)

    t_start = time.perf_counter()
    info = _common.machine_info(_common.VERSIONED_PACKAGES)
    sizes = []
    ok = True
    for r in args.refinements:
        print(f"refinement {r} ...", flush=True)
        s = bench_size(r, args.loads, args.repeats, args.warmup, not args.no_grad)
        ok &= s["max_rel_force"] <= AGREEMENT
        _print_size(s, s["n_loads"], "load step")
        sizes.append(s)
    relax = []
    if not args.no_relaxation:
        for r in args.refinements:
            print(f"relaxation, refinement {r} ...", flush=True)
            s = bench_relaxation(r, args.repeats, args.warmup)
            ok &= s["max_rel_force"] <= AGREEMENT
            _print_size(s, s["steps"], "time step")
            relax.append(s)
    report = render(sizes, info, args, relax)
    print()
    print(report)
    print(f"\n(total {time.perf_counter() - t_start:.0f} s)")
    if write:
        _common.update_results(SECTION, report, path=args.results)
        print(f"wrote section {SECTION!r} of {args.results}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
