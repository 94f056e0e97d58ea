"""Diagnosis cost (issue 6): where the time of one ``fitting.diagnose`` goes, stage by stage,
against a plain base-model fit of the same curve measured in the same run.

The curve: the thesis flat punch indented 1 um at 5.1 um/s, held 0.4 s and retracted, 16
points, simulated one mesh level finer than the fit (the diagnosis's own default pairing,
here at small meshes: fit at refinement 1, finer mesh and data at 2) with a hidden force
baseline and 1% noise; every default candidate is tried. Each stage's wall time is read from
the diagnosis's progress messages; the first run compiles (or loads the persistent cache),
the later ones reuse the compiled programs of this process.

    python benchmarks/bench_diagnose.py [--repeats N] [--quick]
"""

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _common  # noqa: E402

START = {"G": 150.0, "mu": 40.0}


def _curve():
    import numpy as np

    from fitting import ForceCurve
    from fitting.model import IndentationModel

    speed, depth_max, hold = 5.1, 1.0, 0.4
    t_in = depth_max / speed
    t = np.linspace(0.0, 2.0 * t_in + hold, 16)
    depth = np.clip(np.minimum(speed * t, depth_max) - np.clip(speed * (t - t_in - hold), 0.0, None), 0.0, None)
    fit_model = IndentationModel(refinement=1, max_depth_step=0.1)
    data_model = fit_model.refined(ForceCurve(t, depth, np.zeros_like(t)))
    truth = {**data_model.defaults(), "G": 185.0, "mu": 31.0, "force_offset": 15.0, "force_tilt": -20.0}
    force = np.asarray(data_model.simulator(ForceCurve(t, depth, np.zeros_like(t)), {**truth, **START})(truth))
    noisy = force + 0.01 * force.max() * np.random.default_rng(0).standard_normal(t.size)
    return fit_model, ForceCurve(t, depth, noisy, {"probe": "flat", "cell_radius_um": 4.0})


def _stages(messages):
    """(stage, seconds) from timestamped progress messages: the time since the previous stage's
    message is the stage's; stages are named by their round."""
    out, last, rnd = [], messages[0][0] if messages else 0.0, 1
    for t, msg in messages[1:]:
        text = msg.strip()
        if text.startswith("added "):
            rnd += 1
            continue
        if text.startswith("base model"):
            name = "base fit, uncorrected"
        elif text.startswith("mesh correction"):
            name = "base fit, settled on the finer mesh"
        elif text.startswith(("screened ", "fitted ")):
            kind, rest = text.split(" ", 1)
            name = f"round {rnd}: {'screen' if kind == 'screened' else 'full fit'} {rest.split(':')[0]}"
        else:
            continue
        out.append((name, t - last))
        last = t
    return out


def run(repeats):
    from fitting.diagnose import diagnose
    from fitting.fit import fit_least_squares

    model, curve = _curve()
    values = {**model.defaults(), **START}

    def base_fit():
        return fit_least_squares(model.residuals(curve, values), values, ("G", "mu"), throw=False)

    def one_diagnosis():
        messages = [(time.perf_counter(), "start")]
        d = diagnose(curve, model=model, values=START, progress=lambda m: messages.append((time.perf_counter(), m)))
        return d, messages

    first_fit, _ = _common.time_once(base_fit)
    fits = _common.time_call(base_fit, repeats=repeats, warmup=0)
    first, (d, messages) = _common.time_once(one_diagnosis)
    later, per_stage = [], {}
    for _ in range(max(1, repeats - 1)):
        wall, (d, messages) = _common.time_once(one_diagnosis)
        later.append(wall)
        for name, seconds in _stages(messages):
            per_stage.setdefault(name, []).append(seconds)
    return first_fit, fits, first, later, per_stage, d


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="2 repeats; print, do not write RESULTS.md")
    args = parser.parse_args(argv)
    import statistics

    from jaxcell._config import enable_compilation_cache

    enable_compilation_cache()
    repeats = 2 if args.quick else args.repeats
    first_fit, fits, first, later, per_stage, d = run(repeats)
    later_median = statistics.median(later)
    rows = [[name, f"{statistics.median(s):.1f}", f"{statistics.median(s) / fits.median:.1f}"] for name, s in per_stage.items()]
    info = _common.machine_info()
    body = "\n".join([
        "## Diagnosis cost (`benchmarks/bench_diagnose.py`)",
        "",
        _common.machine_markdown(info),
        "- One curve: flat punch 1 um at 5.1 um/s, 0.4 s hold, retract; 16 points; data one mesh level finer than the fit "
        "(fit refinement 1, finer mesh 2) with a hidden force baseline (15 pN, -20 pN/um) and 1% noise; every default "
        f"candidate; the default per-candidate mesh correction. Added: {', '.join(d.added) or 'none'}.",
        f"- Baseline, a base-model fit (G, mu) of the same curve on the fit mesh: first {first_fit:.1f} s, then "
        f"{_common.fmt_timing_ms(fits)} ms (median of {fits.n}).",
        f"- The whole diagnosis: first {first:.0f} s (compiling, or loading the persistent cache), then {later_median:.0f} s "
        f"(median of {len(later)}): **{later_median / fits.median:.0f} base fits**.",
        "",
        "### Stages of the later runs (median seconds; each stage ends with its progress message)",
        "",
        _common.markdown_table(["stage", "seconds", "base fits"], rows),
        "",
    ])
    print(body)
    if not args.quick:
        _common.update_results("bench_diagnose", body)


if __name__ == "__main__":
    main()
