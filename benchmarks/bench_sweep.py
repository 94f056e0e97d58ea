"""Sweep throughput (issue 8): the same indentation sweep (thesis Table II flat punch, Maxwell
G over 8 values, refinement 1) run case by case (Loop) and as vmapped chunks (Vmapped), in one
process after compilation; medians over repeats, interleaved, as cases per second and the
ratio vmapped / looped. With ``--task transit``: transits (a cell of radius 1 um, R* 0.75 and
0.8, a* 3 and 4, refinement 1) by the host march one by one, and by the compiled march
(``transit_batch``) one case at a time and as one vmapped batch.

    python benchmarks/bench_sweep.py [--task indentation|transit] [--repeats N] [--cases N] [--quick]
"""

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _common  # noqa: E402


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--cases", type=int, default=8)
    parser.add_argument("--refinement", type=int, default=1)
    parser.add_argument("--quick", action="store_true", help="2 repeats; print, do not write RESULTS.md")
    parser.add_argument("--task", choices=("indentation", "transit"), default="indentation")
    args = parser.parse_args(argv)
    if args.task == "transit":
        return transit_main(args)
    import jax
    import numpy as np

    from jaxcell._config import enable_compilation_cache
    from jaxcell.sweeps import IndentationSweep
    from jaxcell.sweeps.tasks import _compiled

    enable_compilation_cache()
    repeats = 2 if args.quick else args.repeats
    task = IndentationSweep(refinement=args.refinement)
    G = np.geomspace(10.0, 200.0, args.cases)
    columns = {a: np.full(args.cases, float(getattr(task, a))) for a in task.axes}
    columns["G"] = G
    looped, batched = _compiled(task, False), _compiled(task, True)

    def loop():
        return [looped(*(jax.numpy.asarray(columns[a][i]) for a in task.axes)) for i in range(args.cases)]

    def vmap():
        return batched(*(jax.numpy.asarray(columns[a]) for a in task.axes))

    cold = {}
    for name, fn in (("loop", loop), ("vmap", vmap)):
        cold[name] = _common.time_once(lambda: _common.block(fn()))[0]
        print(f"{name}: first call {cold[name]:.1f} s", file=sys.stderr, flush=True)
    timings = _common.time_interleaved({"loop": loop, "vmap": vmap}, repeats=repeats, warmup=0)
    ratio = timings["loop"].median / timings["vmap"].median
    info = _common.machine_info()
    rows = [[name, f"{cold[name]:.1f}", _common.fmt_timing_ms(timings[name]), f"{args.cases / timings[name].median:.2f}"]
            for name in ("loop", "vmap")]
    body = "\n".join([
        "## Sweep throughput (`benchmarks/bench_sweep.py`)",
        "",
        _common.machine_markdown(info),
        f"- {args.cases} indentation cases (flat punch 1 um, 1.5 um at 5.1 um/s and back, gamma 31 pN/um, Maxwell mu 15 Pa s, "
        f"G {G[0]:g}-{G[-1]:g} Pa), refinement {args.refinement}; {repeats} interleaved repeats after the first call "
        "(which compiles, or loads from the persistent cache)",
        "",
        _common.markdown_table(["executor", "first call (s)", "whole sweep, median (min-max)", "cases per s"], rows),
        "",
        f"- vmapped / looped throughput: **{ratio:.2f}x** (no goal is set; on 2 CPU cores a batch runs every case "
        "for as many steps and Newton iterations as its slowest one)",
        "",
    ])
    print(body)
    if not args.quick:
        _common.update_results("bench_sweep", body)


def transit_main(args):
    from jaxcell._config import enable_compilation_cache
    from jaxcell.flow.transit import transit, transit_batch
    from jaxcell.materials import maxwell

    enable_compilation_cache()
    repeats = 2 if args.quick else args.repeats
    n = min(args.cases, 4)
    geometry = [(0.75, 3.0), (0.8, 4.0), (0.75, 4.0), (0.8, 3.0)][:n]
    cases = [dict(material=maxwell(100.0 * (1 + i), 10.0), tension=1.0, pressure_drop=0.5 + 2.0 * (1.0 / R - 1.0),
                  min_radius=R, curvature_radius=a, delta=0.05) for i, (R, a) in enumerate(geometry)]
    common = dict(capillary_radius=1.5, cell_radius=1.0, refinement=args.refinement, target_displacement=0.1)
    fns = {
        "host march, one by one (Loop)": lambda: [transit(**c, **common).transit_time_s for c in cases],
        "compiled march, one by one (Vmapped(1))": lambda: [transit_batch([c], **common)[0].transit_time_s for c in cases],
        f"compiled march, one batch of {n} (Vmapped({n}))": lambda: [r.transit_time_s for r in transit_batch(cases, **common)],
    }
    cold, out = {}, {}
    for name, fn in fns.items():
        cold[name], out[name] = _common.time_once(fn)
        print(f"{name}: first call {cold[name]:.1f} s", file=sys.stderr, flush=True)
    base = out["host march, one by one (Loop)"]
    worst = max(abs(t / b - 1.0) for v in out.values() for t, b in zip(v, base))
    timings = _common.time_interleaved(fns, repeats=repeats, warmup=0)
    loop = timings["host march, one by one (Loop)"].median
    info = _common.machine_info()
    rows = [[name, f"{cold[name]:.1f}", f"{timings[name].median:.1f} ({timings[name].min:.1f}-{timings[name].max:.1f})",
             f"{n / timings[name].median:.3f}", f"{loop / timings[name].median:.2f}"] for name in fns]
    body = "\n".join([
        "## Transit sweep throughput (`benchmarks/bench_sweep.py --task transit`)",
        "",
        _common.machine_markdown(info),
        f"- {n} transits of a cell of radius 1 um (Maxwell 100-{100 * n:g} Pa, 10 Pa s; gamma 1 pN/um; dp_eff 0.5 Pa; "
        f"capillary 1.5 um; R_min 0.75-0.8 um, a 3-4 um; delta 0.05 um; steps of 0.1 um), refinement {args.refinement}; "
        f"{repeats} interleaved repeats after the first call (which compiles, or loads from the persistent cache)",
        f"- the three give the same transit times to {worst:.1e} relative",
        "",
        _common.markdown_table(["march", "first call (s)", "whole sweep, median (min-max) (s)", "cases per s",
                                "throughput / host loop"], rows),
        "",
    ])
    print(body)
    if not args.quick:
        _common.update_results("bench_sweep_transit", body)


if __name__ == "__main__":
    main()
