"""The dimensional transit times of thesis sec. 7 (issue 7): dp 28 Pa, R_min 2.5 um, cell radius
4 um, gamma 31 pN/um, the three Table IV cells at a* 40 and 2, with both tension laws, and a mesh
and step convergence study.

    python benchmarks/studies/thesis_transits.py            # the 12 transits and 8 convergence runs (about 40 minutes),
                                                            # then the passive cell at 30.8 Pa s (8 runs, about 12 minutes)

Capillary radius 6 um, refinement 2, delta 0.1 um, plasma 1e-3 Pa s, the compiled march (the
host march's steps and numbers). Convergence: refinement 3, and the step halved (the cell moves
R/80 per step instead of R/40), for the passive cell at a* 40 and the 1e-9 M cell at a* 2.
Every run is appended to ``results/thesis_transits.json`` when it finishes (atomically), and a
run already there is not repeated.
"""

import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from recovery import _load, _save  # noqa: E402

from jaxcell._config import enable_compilation_cache  # noqa: E402
from jaxcell.flow.transit import transit  # noqa: E402
from jaxcell.materials import maxwell  # noqa: E402

OUT = os.path.join(HERE, "results", "thesis_transits.json")
#: Table IV's (G Pa, mu Pa s); "passive 30.8" is the passive cell with the viscosity that sec. 7 and
#: the abstract give it (30.8 Pa s; Table IV rounds it to 31)
CELLS = {"passive": (185.0, 31.0), "1e-9 M": (625.0, 104.0), "1e-6 M": (1350.0, 225.0), "passive 30.8": (185.0, 30.8)}
#: thesis sec. 7 (s): cell -> {a*: time}
THESIS = {"passive": {40: 1.1, 2: 6.39}, "1e-9 M": {40: 5.00, 2: 25.0}, "1e-6 M": {40: 10.8, 2: 54.1}}
THESIS["passive 30.8"] = THESIS["passive"]
CELL_RADIUS, DP, R_MIN, GAMMA = 4.0, 28.0, 2.5, 31.0
LAWS = ("isotropic", "initial_stress")


def runs():
    for law in LAWS:
        for cell in ("passive", "1e-9 M", "1e-6 M"):
            for a_star in (40, 2):
                yield dict(cell=cell, a_star=a_star, tension_law=law, refinement=2, step=CELL_RADIUS / 40.0)
    for law in LAWS:
        for cell, a_star in (("passive", 40), ("1e-9 M", 2)):
            yield dict(cell=cell, a_star=a_star, tension_law=law, refinement=3, step=CELL_RADIUS / 40.0)
            yield dict(cell=cell, a_star=a_star, tension_law=law, refinement=2, step=CELL_RADIUS / 80.0)
    # the sec. 7 viscosity, with the thesis's tension law: both a*, then refinement 3 and the step
    # halved, apart and together
    for a_star in (40, 2):
        for refinement, step in ((2, CELL_RADIUS / 40.0), (3, CELL_RADIUS / 40.0), (2, CELL_RADIUS / 80.0),
                                 (3, CELL_RADIUS / 80.0)):
            yield dict(cell="passive 30.8", a_star=a_star, tension_law="initial_stress", refinement=refinement, step=step)


def run(spec) -> dict:
    G, mu = CELLS[spec["cell"]]
    t0 = time.perf_counter()
    r = transit(maxwell(G, mu), tension=GAMMA, pressure_drop=DP, capillary_radius=6.0, min_radius=R_MIN,
                curvature_radius=spec["a_star"] * CELL_RADIUS, cell_radius=CELL_RADIUS, refinement=spec["refinement"],
                target_displacement=spec["step"], march="compiled", tension_law=spec["tension_law"])
    thesis = THESIS[spec["cell"]][spec["a_star"]]
    return {**spec, "G_Pa": G, "mu_Pa_s": mu, "transit_time_s": r.transit_time_s, "thesis_s": thesis,
            "ratio": None if r.transit_time_s is None else r.transit_time_s / thesis, "steps": int(len(r.times) - 1),
            "volume_change": float(abs(r.volumes / r.volumes[0] - 1.0).max()), "min_gap_um": r.min_gap_um,
            "error": r.error, "wall_s": time.perf_counter() - t0}


def main():
    enable_compilation_cache()
    records = _load(OUT)
    key = lambda d: (d["cell"], d["a_star"], d["tension_law"], d["refinement"], d["step"])  # noqa: E731
    done = {key(r) for r in records}
    for spec in runs():
        if key(spec) in done:
            continue
        rec = run(spec)
        records.append(rec)
        _save(OUT, records)
        print(json.dumps(rec), flush=True)


if __name__ == "__main__":
    main()
