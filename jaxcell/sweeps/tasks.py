"""What a sweep computes for one case. A task holds the fixed settings; a case supplies the swept
parameters (a dict of numbers, any subset of the task's ``axes``; the rest take the task's
defaults).

``IndentationSweep`` is batched: one compiled program runs a whole chunk of cases under
``jax.vmap`` (material, cell radius and probe radius are inputs over one mesh topology, so a new
geometry is not a recompilation), and a case whose solve fails is flagged by the solver's result
code instead of stopping the chunk. ``TransitSweep`` is batched too: a chunk of transits (G*, R*,
a* varied over one mesh topology) is one vmapped march in which the plasma mesh is rebuilt in
jax.numpy and each case adapts its own steps (``flow.transit.transit_batch``).
"""

from __future__ import annotations

import abc
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..validate import ParameterError, check_choice
from ..contact import FlatPunch
from ..materials import maxwell
from ..problems.indentation import indent, indentation_problem, stiffness, triangle_program, with_cell_radius, with_probe
from ..solvers.newton import RESULTS


def _check_case(task, params: dict) -> dict:
    unknown = sorted(set(params) - set(task.axes))
    if unknown:
        raise ParameterError(f"sweep parameter {unknown[0]!r} is not one of {', '.join(task.axes)}")
    full = {name: float(getattr(task, name)) for name in task.axes}
    for name, value in params.items():
        value = float(value)
        if not (math.isfinite(value) and value > 0):
            raise ParameterError(f"sweep parameter {name} = {value:g} must be a finite number > 0")
        full[name] = value
    return full


class AbstractSweepTask(eqx.Module):
    """One kind of case. ``axes``: the parameters a case may set (class attribute)."""

    axes = ()

    @abc.abstractmethod
    def describe(self) -> dict:
        """The task's name and fixed settings (JSON-able), stored with the results."""

    @abc.abstractmethod
    def run_case(self, params: dict) -> dict:
        """The result of one case (a JSON-able dict); raises on failure."""

    def full_case(self, params: dict) -> dict:
        """``params`` checked and completed with the task's defaults."""
        return _check_case(self, params)


class AbstractBatchedTask(AbstractSweepTask):
    """A task that also runs a batch of cases as one vmapped program."""

    @abc.abstractmethod
    def run_batch(self, columns: dict) -> tuple[dict, np.ndarray, list]:
        """Cases as columns (name -> (n,) array, every axis present) -> (results as name -> (n, ...)
        arrays, ok flags (n,), error messages (n,) where not ok)."""

    @abc.abstractmethod
    def row_result(self, results: dict, i: int) -> dict:
        """Case ``i`` of a batch's results as the JSON-able dict that ``run_case`` returns."""


class IndentationSweep(AbstractBatchedTask):
    """Maxwell cells with cortical tension indented by a flat punch (thesis Table II) to ``depth``
    at ``speed`` and retracted; swept over G (Pa), mu (Pa s), cell_radius and probe_radius (um).
    Each case reports the stiffness (pN/um, over the downstroke), the peak force (pN), the force
    at the ``outputs`` + 1 report times and the largest volume change."""

    G: float = 14.25
    mu: float = 15.0
    cell_radius: float = 4.0
    probe_radius: float = 1.0
    tension: float = 31.0
    corner_radius: float = 0.15
    depth: float = 1.5
    speed: float = 5.1
    outputs: int = 20
    refinement: int = 2
    max_depth_step: float = 0.05
    axes = ("G", "mu", "cell_radius", "probe_radius")

    def describe(self) -> dict:
        fields = ("G", "mu", "cell_radius", "probe_radius", "tension", "corner_radius", "depth", "speed", "outputs",
                  "refinement", "max_depth_step")
        return {"task": "indentation", **{f: getattr(self, f) for f in fields}}

    def _times(self):
        program = triangle_program(self.depth, self.speed)
        return program, np.linspace(0.0, 2.0 * self.depth / self.speed, self.outputs + 1)

    def _setup(self):
        # Built at the task's reference geometry; each case rescales it (same topology).
        return indentation_problem(maxwell(self.G, self.mu), tension=self.tension, cell_radius=self.cell_radius,
                                   probe=FlatPunch(self.probe_radius, self.corner_radius, 0.0), refinement=self.refinement)

    def _forward(self, setup, G, mu, cell_radius, probe_radius):
        program, times = self._times()
        problem = eqx.tree_at(lambda p: p.material, setup.problem, maxwell(G, mu))
        case = with_cell_radius(eqx.tree_at(lambda s: s.problem, setup, problem), cell_radius)
        case = with_probe(case, FlatPunch(probe_radius, self.corner_radius, 0.0))
        res = indent(case, program, times, max_depth_step=self.max_depth_step, throw=False)
        return {"force_pN": res.force_pN, "volume_change": jnp.max(jnp.abs(res.volume_change)),
                "accepted_steps": res.accepted_steps}, res.result

    def _program(self, batched: bool):
        setup = self._setup()
        fn = lambda G, mu, R, r: self._forward(setup, G, mu, R, r)  # noqa: E731
        return jax.jit(jax.vmap(fn) if batched else fn)

    def run_batch(self, columns: dict):
        fn = _compiled(self, True)
        out, code = fn(*(jnp.asarray(columns[a], dtype=float) for a in self.axes))
        code = np.asarray(code)
        ok = code == RESULTS.successful._value
        messages = [None if k else f"indentation failed: {RESULTS._index_to_message[int(c)]}" for k, c in zip(ok, code)]
        return {k: np.asarray(v) for k, v in out.items()}, ok, messages

    def _depths(self) -> np.ndarray:
        """Probe depth (um) at the report times: the same for every case (kept once per task)."""
        key = (float(self.depth), float(self.speed), int(self.outputs))
        if key not in _DEPTHS:
            program, times = self._times()
            depths = np.array(jax.vmap(program)(jnp.asarray(times)))
            depths.setflags(write=False)  # shared by every row
            _DEPTHS[key] = depths
        return _DEPTHS[key]

    def row_result(self, results: dict, i: int) -> dict:
        force = np.asarray(results["force_pN"][i], dtype=float)
        depth = self._depths()
        return {"stiffness_pN_per_um": float(stiffness(depth, force)), "peak_force_pN": float(np.max(force)),
                "volume_change": float(results["volume_change"][i]), "accepted_steps": int(results["accepted_steps"][i]),
                "force_pN": [float(f) for f in force]}

    def run_case(self, params: dict) -> dict:
        full = self.full_case(params)
        out, code = _compiled(self, False)(*(jnp.asarray(full[a], dtype=float) for a in self.axes))
        if int(code) != RESULTS.successful._value:
            raise RuntimeError(f"indentation failed: {RESULTS._index_to_message[int(code)]}")
        return self.row_result({k: np.asarray(v)[None] for k, v in out.items()}, 0)


_PROGRAMS: dict = {}
_DEPTHS: dict = {}


def _compiled(task, batched: bool):
    """The task's jitted (vmapped) forward, built once per task and mode in this process."""
    key = (repr(sorted(task.describe().items())), batched)
    if key not in _PROGRAMS:
        _PROGRAMS[key] = task._program(batched)
    return _PROGRAMS[key]


class TransitSweep(AbstractBatchedTask):
    """Transit of a Maxwell cell with cortical tension through the thesis constriction (Eq. 3.1),
    swept in the thesis's dimensionless groups: G_star = G / dp_eff, R_star = R_min / R_cell,
    a_star = a / R_cell, with dp_eff = dp - dp_crit held at ``dp_eff`` (Pa) and
    dp_crit = 2 gamma (1/R_min - 1/R_cell) (Eq. 6.4); plasma of ``plasma_viscosity`` (Pa s).
    Reports T_star = T dp_eff / mu and the transit time T (s)."""

    G_star: float = 100.0
    R_star: float = 0.625
    a_star: float = 10.0
    cell_radius: float = 4.0
    mu: float = 30.8
    tension: float = 31.0
    dp_eff: float = 20.0
    capillary_factor: float = 1.5
    delta: float = 0.1
    refinement: int = 2
    plasma_viscosity: float = 1.0e-3
    target_displacement: float | None = None  # um the cell moves per step (None: transit's default, R_cell / 40)
    tension_law: str = "isotropic"  # how the tension acts (``fem.forms.edge_tension_energy``)
    axes = ("G_star", "R_star", "a_star")

    def __check_init__(self):
        from ..fem.forms import TENSION_LAWS

        check_choice("tension_law", self.tension_law, TENSION_LAWS)

    def describe(self) -> dict:
        fields = ("G_star", "R_star", "a_star", "cell_radius", "mu", "tension", "dp_eff", "capillary_factor", "delta",
                  "refinement", "plasma_viscosity")
        out = {"task": "transit", **{f: getattr(self, f) for f in fields}}
        if self.target_displacement is not None:  # (absent from stores made before it existed)
            out["target_displacement"] = self.target_displacement
        if self.tension_law != "isotropic":  # (likewise)
            out["tension_law"] = self.tension_law
        return out

    def _case(self, full: dict) -> dict:
        """The per-case arguments of ``transit`` for a completed case."""
        Rc = self.cell_radius
        rmin = full["R_star"] * Rc
        from ..flow.entry import laplace_threshold

        dp_crit = laplace_threshold(self.tension, rmin, Rc)
        return dict(material=maxwell(full["G_star"] * self.dp_eff, self.mu), tension=self.tension,
                    pressure_drop=self.dp_eff + dp_crit, min_radius=rmin, curvature_radius=full["a_star"] * Rc,
                    delta=self.delta, viscosity=self.plasma_viscosity)

    def _shared(self) -> dict:
        return dict(capillary_radius=self.capillary_factor * self.cell_radius, cell_radius=self.cell_radius,
                    refinement=self.refinement, target_displacement=self.target_displacement, tension_law=self.tension_law)

    def _row(self, res, case: dict) -> dict:
        return {"T_star": res.transit_time_s * self.dp_eff / self.mu, "transit_time_s": res.transit_time_s,
                "dp_Pa": case["pressure_drop"], "min_gap_um": res.min_gap_um, "steps": int(len(res.times) - 1),
                "volume_change": float(np.max(np.abs(res.volumes / res.volumes[0] - 1.0)))}

    def run_case(self, params: dict) -> dict:
        from ..flow.transit import transit

        case = self._case(self.full_case(params))
        res = transit(**case, **self._shared())
        if not res.completed:
            raise RuntimeError("the cell did not leave the constriction within the step limit")
        return self._row(res, case)

    def run_batch(self, columns: dict):
        """One vmapped, compiled march for the whole chunk (``flow.transit.transit_batch``)."""
        from ..flow.transit import transit_batch

        n = len(columns[self.axes[0]])
        cases = [self._case({a: float(columns[a][i]) for a in self.axes}) for i in range(n)]
        results = transit_batch(cases, **self._shared(), throw=False)
        rows, ok, messages = [], np.zeros(n, bool), []
        for i, (res, case) in enumerate(zip(results, cases)):
            error = res.error
            if error is None and not res.completed:
                error = "the cell did not leave the constriction within the step limit"
            ok[i] = error is None
            messages.append(None if error is None else f"transit failed: {error}")
            rows.append(self._row(res, case) if error is None else None)
        return {"rows": rows}, ok, messages

    def row_result(self, results: dict, i: int) -> dict:
        return results["rows"][i]
