"""Aspiration studies behind the tables in docs/verification.md (slow: minutes to tens of minutes on 2 cores).

    python benchmarks/studies/aspiration.py convergence   # Dong's case, refinement 3-5, rtol 1e-2..1e-4
    python benchmarks/studies/aspiration.py threshold     # Newtonian threshold by bisection vs Eq. 2.1
    python benchmarks/studies/aspiration.py flow-rate     # Newtonian continuous-flow rate vs Yeung-Evans

Each prints one JSON object per run.
"""

import json
import sys
import time

import numpy as np

from jaxcell._config import enable_compilation_cache
from jaxcell.flow.entry import laplace_threshold
from jaxcell.materials import maxwell, newtonian
from jaxcell.problems.aspiration import aspirate, aspiration_problem, critical_suction
from jaxcell.problems.transient import StepController

R_CELL, R_PIPETTE, GAMMA = 4.27, 2.14, 31.0


def convergence():
    times = np.linspace(0.0, 3.0, 31)
    for refinement, rtol in ((3, 1e-3), (4, 1e-2), (4, 1e-3), (4, 1e-4), (5, 1e-3)):
        setup = aspiration_problem(maxwell(14.25, 15.0, finite_strain=False), tension=GAMMA, refinement=refinement)
        start = time.perf_counter()
        res = aspirate(setup, 19.6, times, controller=StepController(rtol=rtol))
        L, d = np.asarray(res.length_um), np.asarray(res.displacement_um)
        print(json.dumps({
            "refinement": refinement, "rtol": rtol, "L_um_at_0_1_2_3_s": L[::10].round(4).tolist(),
            "d_um_at_0_3_s": [round(float(d[0]), 4), round(float(d[-1]), 4)],
            "volume_error": float(np.max(np.abs(res.volume_change))), "steps": int(res.accepted_steps),
            "wall_s": round(time.perf_counter() - start, 1),
        }), flush=True)


def threshold():
    setup = aspiration_problem(newtonian(1.0), tension=GAMMA, refinement=4)
    kw = dict(t_end=60.0, max_steps=400, controller=StepController(rtol=1e-3, dt_max=0.5), dt0=1e-2)
    low, high, history = critical_suction(setup, 14.0, 14.5, iterations=3, **kw)
    eq21 = laplace_threshold(GAMMA, R_PIPETTE, R_CELL)
    print(json.dumps({"low_Pa": low, "high_Pa": high, "history": history, "eq_2_1_Pa": eq21}), flush=True)


def flow_rate():
    setup = aspiration_problem(newtonian(1.0), tension=GAMMA, refinement=4)
    times = np.linspace(0.0, 1.5, 61)
    for dp in (17.0, 20.0, 24.0):
        res = aspirate(setup, dp, times, controller=StepController(rtol=1e-3, dt_max=0.02), dt0=1e-3, throw=False, max_steps=600)
        t, L = np.asarray(res.time_s), np.asarray(res.length_um)
        window = (L >= R_PIPETTE) & (L <= 1.5 * R_PIPETTE)
        rate = float(np.polyfit(t[window], L[window], 1)[0])
        m = {name: R_PIPETTE * (dp - crit) / (rate * (1.0 - R_PIPETTE / R_CELL)) for name, crit in (("simulated", 14.19), ("eq_2_1", 14.45))}
        print(json.dumps({"dp_Pa": dp, "rate_um_per_s": rate, "implied_m": m}), flush=True)


if __name__ == "__main__":
    enable_compilation_cache()
    {"convergence": convergence, "threshold": threshold, "flow-rate": flow_rate}[sys.argv[1] if len(sys.argv) > 1 else "convergence"]()
