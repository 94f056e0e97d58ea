"""Sweep throughput (issue 8): the same indentation sweep (thesis Table II flat punch, Maxwell
G over 8 values, refinement 1) run case by case (Loop) and as vmapped chunks (Vmapped), in one
process after compilation; medians over repeats, interleaved, as cases per second and the
ratio vmapped / looped.

    python benchmarks/bench_sweep.py [--repeats N] [--cases N] [--quick]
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
    args = parser.parse_args(argv)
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


if __name__ == "__main__":
    main()
