"""Capillary transit timing (issue 7's performance goal): one transit at R* = 0.625, a* = 10,
G* = 100 (passive viscosity 31 Pa s, gamma 31 pN/um, dp 28 Pa, R_cell 4 um, capillary 6 um)
after compilation, goal at most 60 s wall on 2 CPU cores.

    python benchmarks/bench_transit.py [--repeats N] [--refinement R] [--quick]

The first call compiles (reported as cold); the timed calls reuse the compiled programs in
the same process. Two marches, timed interleaved: the host march (``transit``, a compiled
step per call, the plasma mesh rebuilt between them) and the compiled march
(``transit_batch`` of one case, the whole march one ``lax.while_loop``); the host march is
the baseline of the ratio.
"""

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _common  # noqa: E402


def run(refinement, repeats):
    from jaxcell.flow.entry import laplace_threshold
    from jaxcell.flow.transit import transit, transit_batch
    from jaxcell.materials import maxwell

    dp, gamma, r_cell, r_min = 28.0, 31.0, 4.0, 2.5
    dp_eff = dp - laplace_threshold(gamma, r_min, r_cell)
    case = dict(material=maxwell(100.0 * dp_eff, 31.0), tension=gamma, pressure_drop=dp, min_radius=r_min,
                curvature_radius=10.0 * r_cell, delta=0.1)
    common = dict(capillary_radius=6.0, cell_radius=r_cell, refinement=refinement)
    fns = {"host": lambda: transit(**case, **common), "compiled": lambda: transit_batch([case], **common)[0]}
    cold, res = {}, {}
    for name, fn in fns.items():
        cold[name], res[name] = _common.time_once(fn)
    timings = _common.time_interleaved(fns, repeats=repeats, warmup=0)
    out = {}
    for name in fns:
        steps = len(res[name].times) - 1
        out[name] = (cold[name], timings[name], steps, res[name].transit_time_s * dp_eff / 31.0)
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--refinement", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="2 repeats; print, do not write RESULTS.md")
    args = parser.parse_args(argv)
    from jaxcell._config import enable_compilation_cache

    enable_compilation_cache()
    repeats = 2 if args.quick else args.repeats
    runs = run(args.refinement, repeats)
    info = _common.machine_info()
    host = runs["host"][1].median
    rows = []
    for name, label in (("host", "host march (`transit`)"), ("compiled", "compiled march (`transit_batch`, one case)")):
        cold, timing, steps, t_star = runs[name]
        rows.append([label, f"{cold:.1f}", f"{timing.median:.1f} ({timing.min:.1f}-{timing.max:.1f})", steps,
                     f"{1e3 * timing.median / steps:.0f}", f"{t_star:.4f}", f"{host / timing.median:.2f}",
                     "met" if timing.median <= 60.0 else "not met"])
    body = "\n".join([
        "## Capillary transit (`benchmarks/bench_transit.py`)",
        "",
        _common.machine_markdown(info),
        f"- One transit at R* 0.625, a* 10, G* 100 (Maxwell {100 * 18.7:g} Pa, 31 Pa s; gamma 31 pN/um; dp 28 Pa; "
        f"cell 4 um, capillary 6 um, delta 0.1 um), refinement {args.refinement}; {repeats} interleaved timed repeats "
        "in one process after the first (cold) call",
        "",
        _common.markdown_table(
            ["march", "cold (s)", "after compilation, median (min-max) (s)", "steps", "per step (ms)", "T*",
             "speed / host", "goal <= 60 s"], rows),
        "",
    ])
    print(body)
    if not args.quick:
        _common.update_results("bench_transit", body)


if __name__ == "__main__":
    main()
