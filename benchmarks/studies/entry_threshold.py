"""The entry threshold of a Newtonian drop with tension pushed by plasma flow into a narrower
tube (issue 7: against Eq. 2.1/6.4), measured by bisection with the fluid-structure march and
compared with the Young-Laplace threshold of the same geometry (``flow.entry``).

    python benchmarks/studies/entry_threshold.py          # three film thicknesses (about 25 minutes)

The drop: radius 1 um, viscosity 1 Pa s, tension 1 pN/um; capillary 1.25 um, entrance arc of
2 um, tube 0.5 um (contact-surface radii); refinement 3. A run "enters" when its front passes
1.25 tube radii into the tube within 20 s (20 relaxation times mu a / gamma), and is "held"
if it has not by then; a run whose mesh degenerates first (the held drop circulates, see
``flow.entry.tube_entry``) is undecided: the bisection then tries once each the midpoints on either side of it and stops. The film between
the contact surface and the wall (delta) carries the plasma that leaks past the stuck drop,
and its shear pushes the drop in, so the threshold is bracketed at delta 0.05, 0.025 and
0.0125 um (as fractions of the Young-Laplace threshold). The held drop's front at 0.85 of the
threshold is compared with the Young-Laplace equilibrium, extrapolated linearly in delta to no
film from the two thinnest films.
Every bisection step is appended to ``results/entry_threshold.json`` (atomically); a run
already there is not repeated.
"""

import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from recovery import _load, _save  # noqa: E402

from jaxcell._config import enable_compilation_cache  # noqa: E402
from jaxcell.flow.entry import laplace_entry_equilibrium, laplace_entry_threshold, tube_entry  # noqa: E402
from jaxcell.materials import newtonian  # noqa: E402

OUT = os.path.join(HERE, "results", "entry_threshold.json")
GEOMETRY = dict(capillary_radius=1.25, tube_radius=0.5, entrance_radius=2.0)
DROP = dict(tension=1.0, cell_radius=1.0)
DELTAS = (0.05, 0.025, 0.0125)
REFINEMENT, T_END, BRACKET, ITERATIONS = 3, 20.0, (0.85, 1.1), 5


def laplace() -> dict:
    return laplace_entry_threshold(**DROP, **GEOMETRY)


def run(delta: float, fraction: float) -> dict:
    dp = fraction * laplace()["threshold_Pa"]
    t0 = time.perf_counter()
    r = tube_entry(newtonian(1.0), pressure_drop=dp, delta=delta, t_end=T_END, refinement=REFINEMENT, throw=False,
                   **DROP, **GEOMETRY)
    outcome = "entered" if r.entered else ("failed" if r.error else "held")
    return dict(delta_um=delta, fraction=fraction, pressure_drop_Pa=dp, outcome=outcome, entered=r.entered, error=r.error,
                front_z_um=float(r.front_z[-1]),
                t_s=float(r.times[-1]), steps=int(len(r.times) - 1),
                volume_change=float(np.max(np.abs(r.volumes / r.volumes[0] - 1.0))), min_gap_um=r.min_gap_um,
                wall_s=time.perf_counter() - t0)


def bracket(records, delta):
    """(held, entered) fractions of the Laplace threshold for one film thickness."""
    mine = [r for r in records if r["delta_um"] == delta]
    held = max([r["fraction"] for r in mine if r["outcome"] == "held"], default=None)
    entered = min([r["fraction"] for r in mine if r["outcome"] == "entered"], default=None)
    return held, entered


def summary(records) -> dict:
    lap = laplace()
    rows = []
    for delta in DELTAS:
        held, entered = bracket(records, delta)
        if held is not None and entered is not None:
            rows.append(dict(delta_um=delta, held=held, entered=entered))
    out = dict(laplace_Pa=lap["threshold_Pa"], eq_2_1_Pa=lap["eq_2_1_Pa"], rear_radius_um=lap["rear_radius_um"], rows=rows)
    # the held shape at the bracket's lower end against the Young-Laplace equilibrium
    low = BRACKET[0]
    static = laplace_entry_equilibrium(pressure_drop=low * lap["threshold_Pa"], **DROP, **GEOMETRY)["front_z_um"]
    held = sorted((r["delta_um"], r["front_z_um"]) for r in records if r["fraction"] == low and r["outcome"] == "held")
    out["held_front"] = dict(fraction=low, laplace_front_z_um=static,
                             fe_front_z_um={str(d): z for d, z in held})
    if len(held) >= 2:
        (d1, z1), (d2, z2) = held[0], held[1]  # the two thinnest films
        out["held_front"].update(offset_ratio=(z2 - static) / (z1 - static),
                                 extrapolated_front_z_um=z1 - d1 * (z2 - z1) / (d2 - d1))
    return out


def main():
    enable_compilation_cache()
    records = _load(OUT)

    def once(delta, fraction):
        key = (delta, round(fraction, 10))
        hit = [r for r in records if (r["delta_um"], round(r["fraction"], 10)) == key]
        if hit:
            return hit[0]
        rec = run(delta, fraction)
        records.append(rec)
        _save(OUT, records)
        print(json.dumps(rec), flush=True)
        return rec

    for delta in DELTAS:
        low, high = BRACKET
        for f, want in ((low, False), (high, True)):
            if (once(delta, f)["outcome"] == "entered") is not want:
                raise SystemExit(f"entry_threshold: {f} x the Laplace threshold does not bracket delta = {delta}")
        for _ in range(ITERATIONS):
            mid = round(0.5 * (low + high), 10)
            rec = once(delta, mid)
            if rec["outcome"] == "failed":  # undecided: one more step on either side of it, then stop
                for side in (0.5 * (low + mid), 0.5 * (mid + high)):
                    side = round(side, 10)
                    out = once(delta, side)["outcome"]
                    if out == "entered":
                        high = min(high, side)
                    elif out == "held":
                        low = max(low, side)
                break
            if rec["outcome"] == "entered":
                high = mid
            else:
                low = mid
    print(json.dumps(summary(records), indent=1))


if __name__ == "__main__":
    main()
