"""Where the compile time of one indentation cycle goes.

One Table II cycle (flat punch, 1 um at 5.1 um/s and back; Maxwell 185 Pa / 31 Pa s, gamma
31 pN/um), forward mode, the whole ``indent`` call jitted, with JAX's persistent cache off:

- trace, lower and XLA compile times (median over ``--repeats`` fresh lowerings);
- the program's size in StableHLO operations, and the operations each jaxcell function
  contributes, inclusive of what it calls (each operation carries the source frames of the
  Python that emitted it; an operation is counted once per enclosing function). A function
  that appears twice in the program (two Newton loops, say) is compiled twice.

The compile time of a JAX program grows with its operation count, not with the mesh: every
element and quadrature point is one vmapped body. The table shows which parts of a step are
emitted more than once.

``python benchmarks/profile_compile.py [--refinement 2] [--repeats 3]`` writes its section of
RESULTS.md (``--no-write`` or ``--quick``, refinement 1 and one round, print only).
"""

from __future__ import annotations

import argparse
import ast
import collections
import functools
import os
import re
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import _common  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@functools.lru_cache(None)
def _functions(path: str) -> tuple:
    """(first line, last line, qualified name) of every function defined in ``path``."""
    with open(path) as f:
        tree = ast.parse(f.read())
    out = []

    def visit(node, prefix):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = f"{prefix}{child.name}"
                out.append((child.lineno, child.end_lineno, name))
                visit(child, name + ".")
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.")

    visit(tree, "")
    return tuple(out)


def _enclosing(path: str, line: int) -> str:
    """The innermost function of ``path`` around ``line`` (module level if none)."""
    best = None
    for first, last, name in _functions(path):
        if first <= line <= last and (best is None or first >= best[0]):
            best = (first, name)
    rel = os.path.relpath(path, ROOT)
    return f"{rel}:{best[1] if best else '<module>'}"


def operation_counts(text: str) -> tuple[int, collections.Counter]:
    """The number of StableHLO operations in ``text`` (a module printed with debug info) and,
    for each jaxcell function, the operations emitted inside it (inclusive)."""
    locs = dict(re.findall(r"^#(loc\d*) = (loc\(.*\))$", text, re.M))

    @functools.lru_cache(None)
    def frames(key):
        out = []
        for path, line, ref in re.findall(r'"(/[^"]+\.py)":(\d+)|#(loc\d*)', locs.get(key, "")):
            out.extend([(path, int(line))] if path else frames(ref))
        return tuple(out)

    per_loc = collections.Counter(re.findall(r'^\s*(?:%\S+ = )?"?stablehlo\.\w+.*loc\(#(loc\d*)\)$', text, re.M))
    inclusive = collections.Counter()
    package = os.path.join(ROOT, "jaxcell")
    for key, n in per_loc.items():
        names = {_enclosing(p, line) for p, line in frames(key) if os.path.realpath(p).startswith(os.path.realpath(package))}
        for name in names:
            inclusive[name] += n
    return sum(per_loc.values()), inclusive


def _cycle_program(refinement: int):
    import jax
    import numpy as np

    from jaxcell.materials import maxwell
    from jaxcell.problems.indentation import indent, indentation_problem, triangle_program

    setup = indentation_problem(maxwell(185.0, 31.0), tension=31.0, refinement=refinement)
    program = triangle_program(1.0, 5.1)
    times = np.linspace(0.0, 2.0 / 5.1, 31)

    def force(G):
        import equinox as eqx

        problem = eqx.tree_at(lambda p: p.material, setup.problem, maxwell(G, 31.0))
        return indent(eqx.tree_at(lambda s: s.problem, setup, problem), program, times, adjoint="forward").force_pN

    return jax.jit(force), 185.0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--refinement", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--top", type=int, default=18, help="functions listed (default 18)")
    parser.add_argument("--no-write", action="store_true", help="print only; leave RESULTS.md as it is")
    parser.add_argument("--quick", action="store_true", help="refinement 1, one round; prints only")
    args = parser.parse_args(argv)
    if args.quick:
        args.refinement, args.repeats, args.no_write = 1, 1, True

    import jax

    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_enable_compilation_cache", False)

    stages = collections.defaultdict(list)
    for _ in range(args.repeats):
        jax.clear_caches()  # each round traces, lowers and compiles afresh
        fn, x = _cycle_program(args.refinement)
        t0 = time.perf_counter()
        traced = fn.trace(x)
        t1 = time.perf_counter()
        lowered = traced.lower()
        t2 = time.perf_counter()
        lowered.compile()
        t3 = time.perf_counter()
        for name, t in (("trace", t1 - t0), ("lower", t2 - t1), ("XLA compile", t3 - t2)):
            stages[name].append(t)
    total, inclusive = operation_counts(lowered.as_text(debug_info=True))

    rows = [(name, f"{statistics.median(ts):.2f} ({min(ts):.2f}-{max(ts):.2f})") for name, ts in stages.items()]
    lines = [
        f"One Table II cycle at refinement {args.refinement}, forward, `indent` jitted whole, persistent cache off; "
        f"median (min-max) of {args.repeats} fresh lowerings.",
        "",
        _common.markdown_table(["stage", "seconds"], rows, "lr"),
        "",
        f"**{total} StableHLO operations.** Operations emitted inside each function (inclusive), the {args.top} largest:",
        "",
        _common.markdown_table(
            ["function", "operations", "share"],
            [(f"`{name}`", n, f"{n / total:.0%}") for name, n in inclusive.most_common(args.top)], "lrr"),
        "",
    ]
    start, step = inclusive["jaxcell/solvers/newton.py:continuation_solve"], inclusive["jaxcell/solvers/newton.py:root_solve"]
    if start and step:
        lines += [
            f"- The instantaneous start (`continuation_solve`) emits a Newton loop of its own, {start / total:.0%} of the "
            f"program, beside the time step's (`root_solve`, {step / total:.0%}): one Newton loop for both would take "
            "about that share off the program, and so off its compile time.",
            "",
        ]
    lines.append(_common.machine_markdown(_common.machine_info()))
    body = "\n".join(lines)
    print(body)
    if not args.no_write:
        _common.update_results("profile_compile", "## Compile profile of one indentation cycle (`benchmarks/profile_compile.py`)\n\n" + body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
