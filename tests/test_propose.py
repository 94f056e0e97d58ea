"""The separating experiment (fitting.propose): the criterion against closed-form least
squares on linear models, the protocol library, the command line's --propose; one small
finite-element case (slow)."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

from jaxcell import ParameterError
from fitting import ForceCurve
from fitting.diagnose import Ambiguity, Candidate, Diagnosis, _statement
from fitting.fit import CompiledResiduals, fit_least_squares
from fitting.propose import (
    Protocol, Proposal, default_protocols, misfit, propose_protocol, rank_protocols, retimed, simulate_protocol, with_hold,
)
from fitting.residuals import summarise

TEMPLATE = {"c0": 1.0, "c1": 0.0, "c2": 0.0, "c3": 0.0}
SIGMA_MEASURED, SIGMA_NEW = 0.05, 0.1


def _toy(g, x=np.linspace(0.0, 1.0, 20), seed=0):
    """A linear superset y = c0 + c1 x + c2 g(x) + c3 x^3 with data y = 1 + 0.8 x + noise on
    ``x``: the measured residual and the residual of a protocol (its depths are the x)."""
    y = 1.0 + 0.8 * x + SIGMA_MEASURED * np.random.default_rng(seed).standard_normal(x.size)

    def predict(v, at):
        return v["c0"] + v["c1"] * at + v["c2"] * g(at) + v["c3"] * at**3

    measured = CompiledResiduals(lambda v: (predict(v, jnp.asarray(x)) - jnp.asarray(y)) / SIGMA_MEASURED, TEMPLATE)

    def residual_for(protocol):
        return CompiledResiduals(lambda v: predict(v, jnp.asarray(protocol.depth_um)) / SIGMA_NEW, TEMPLATE)

    def rival(name, free):
        fit = fit_least_squares(measured, TEMPLATE, free, bounds={n: (None, None) for n in free if n != "c0"})  # c0: log
        return Candidate(name, fit, 0.0, 0.0)

    return x, measured, residual_for, rival


def _program(name, depths):
    depths = np.asarray(depths, dtype=float)
    return Protocol(name, f"points at x = {depths}", np.arange(depths.size, dtype=float), depths)


def test_the_separation_is_the_refit_cost_of_a_linear_rival():
    """For models linear in their parameters the projected residual is exactly the cost of
    the other rival refitted (numpy lstsq) to the true one's noise-free predictions over the
    measured and the new points, each over its noise; to 1e-9 (the fitted coordinates, log for
    c0, do not change it). A: c0 + c1 x, B: c0 + c2 x^2 + c3 x^3; the expected BIC difference
    adds (k_B - k_A)(ln n - 1)."""
    x, measured, residual_for, rival = _toy(lambda at: at**2)
    a, b = rival("line", ("c0", "c1")), rival("curve", ("c0", "c2", "c3"))
    new = np.linspace(1.0, 3.0, 7)
    proposal = rank_protocols([a, b], measured, [_program("far", new), _program("near", np.linspace(0.2, 0.8, 7))], residual_for)

    def predict(v, at):
        return v["c0"] + v["c1"] * at + v["c2"] * at**2 + v["c3"] * at**3

    def refit_cost(truth, columns):
        target = np.concatenate([predict(truth.fit.values, x) / SIGMA_MEASURED, predict(truth.fit.values, new) / SIGMA_NEW])
        X = np.concatenate([np.stack([f(x) for f in columns], 1) / SIGMA_MEASURED, np.stack([f(new) for f in columns], 1) / SIGMA_NEW])
        e = target - X @ np.linalg.lstsq(X, target, rcond=None)[0]
        return float(e @ e)

    one = np.ones_like
    expected = {("line", "curve"): refit_cost(a, [one, lambda t: t**2, lambda t: t**3]),
                ("curve", "line"): refit_cost(b, [one, lambda t: t])}
    far = next(s for s in proposal.ranked if s.protocol.name == "far")
    n = x.size + new.size
    for p in far.pairs:
        assert p.chi2 == pytest.approx(expected[p.true, p.refitted], rel=1e-9)
        k = {"line": 2, "curve": 3}
        assert p.delta_bic == pytest.approx(p.chi2 + (k[p.refitted] - k[p.true]) * (np.log(n) - 1.0), rel=1e-12)
    assert far.separation == pytest.approx(min(expected.values()), rel=1e-9) and far.points == n
    assert proposal.best is far and proposal.ranked[1].protocol.name == "near" and proposal.separation > proposal.ranked[1].separation
    # the measured curve alone: the same refit over its points only
    assert proposal.measured_only == pytest.approx(min(
        float(np.sum(((predict(t.fit.values, x) - np.stack([one(x)] + cols, 1) @ np.linalg.lstsq(
            np.stack([one(x)] + cols, 1), predict(t.fit.values, x), rcond=None)[0]) / SIGMA_MEASURED) ** 2))
        for t, cols in ((a, [x**2, x**3]), (b, [x]))), rel=1e-8)


def test_the_misfit_does_not_depend_on_the_columns_units():
    """Scaling a column (a parameter's unit or coordinate) by 1e9 leaves the span, and the
    misfit, as they were; a rank-deficient Jacobian projects onto its span only."""
    rng = np.random.default_rng(1)
    J, r = rng.standard_normal((12, 3)), rng.standard_normal(12)
    e = r - J @ np.linalg.lstsq(J, r, rcond=None)[0]
    assert misfit(r, J) == pytest.approx(float(e @ e), rel=1e-10)
    assert misfit(r, J * np.array([1e9, 1.0, 1e-7])) == pytest.approx(float(e @ e), rel=1e-8)
    twice = np.concatenate([J, J[:, :1] * 3.0], 1)  # a fourth column along the first
    assert misfit(r, twice) == pytest.approx(float(e @ e), rel=1e-8)
    assert misfit(r, np.zeros((12, 0))) == pytest.approx(float(r @ r))


def test_a_protocol_on_which_the_rivals_agree_separates_nothing_and_is_ranked_last():
    """B's term g(x) = x + max(x - 1, 0)^2 is A's x on the measured points (x <= 1): both
    rivals fit them alike, and on new points inside [0, 1] they predict the same, so the
    expected separation is 0 (to rounding, 1e-12 of the separating protocol's) and that
    protocol is ranked last; beyond x = 1 they part."""
    x, measured, residual_for, rival = _toy(lambda at: at + jnp.maximum(at - 1.0, 0.0) ** 2)
    a, b = rival("x", ("c0", "c1")), rival("hinge", ("c0", "c2"))
    assert np.allclose(a.fit.residuals, b.fit.residuals, atol=1e-8)
    protocols = [_program("inside", np.linspace(0.1, 0.9, 9)), _program("beyond", np.linspace(1.0, 2.5, 9)),
                 _program("edge", [0.5, 1.0, 1.2])]
    proposal = rank_protocols([a, b], measured, protocols, residual_for)
    assert [s.protocol.name for s in proposal.ranked] == ["beyond", "edge", "inside"]
    assert proposal.ranked[-1].separation < 1e-12 * proposal.separation and proposal.measured_only < 1e-12 * proposal.separation
    assert proposal.separation > 100.0
    lines = proposal.report_lines()
    assert lines[0].startswith("round 1: to separate x and hinge, measure beyond (points at x")
    assert lines[1].split() == ["protocol", "points", "separation", "delta", "BIC", "S(x->hinge)", "S(hinge->x)"]
    assert [line.split()[0] for line in lines[2:]] == ["beyond", "edge", "inside"]
    out = json.loads(json.dumps(proposal.to_json()))
    assert out["best"] == "beyond" and out["expected_separation"] == pytest.approx(proposal.separation)
    assert [p["name"] for p in out["protocols"]] == ["beyond", "edge", "inside"]
    assert out["protocols"][0]["depth_um"] == pytest.approx(list(np.linspace(1.0, 2.5, 9)))
    assert {(p["true"], p["refitted"]) for p in out["protocols"][0]["pairs"]} == {("x", "hinge"), ("hinge", "x")}


def test_a_protocol_the_simulation_cannot_run_is_ranked_last_with_its_reason():
    x, measured, residual_for, rival = _toy(lambda at: at**2)
    a, b = rival("line", ("c0", "c1")), rival("curve", ("c0", "c2"))

    def failing(protocol):
        if protocol.name == "broken":
            return CompiledResiduals(lambda v: jnp.full(len(protocol), jnp.nan) * v["c0"], TEMPLATE)
        return residual_for(protocol)

    proposal = rank_protocols([a, b], measured, [_program("broken", [1.0, 2.0, 3.0]), _program("far", [1.0, 2.0, 3.0])], failing)
    assert [s.protocol.name for s in proposal.ranked] == ["far", "broken"]
    assert np.isnan(proposal.ranked[1].separation) and "the simulation fails" in proposal.ranked[1].error
    assert json.loads(json.dumps(proposal.to_json()))["protocols"][1]["separation"] is None


def _cycle(n=11, speed=5.0, depth=1.0):
    t_in = depth / speed
    t = np.linspace(0.0, 2.0 * t_in, n)
    return ForceCurve(t, depth - np.abs(depth - speed * t), np.zeros_like(t))


def test_the_default_library_deeper_slower_faster_and_a_hold():
    """A triangular cycle to 1 um at 5 um/s: the deeper cycles reach 1.5 and 2 um at 5 um/s,
    the slower and faster ones 1 um at 1.25 and 20 um/s; the hold keeps the approach and the
    retract as they were (5 um/s) and holds the deepest point for 4 x the approach (0.8 s),
    sampled at the approach's interval (0.02 s: 40 new points, at most the curve's 11)."""
    curve = _cycle()
    lib = {p.name: p for p in default_protocols(curve)}
    assert list(lib) == ["deeper x1.5", "deeper x2", "speed x0.25", "speed x4", "hold"]

    def speeds(p):
        return np.abs(np.diff(p.depth_um) / np.diff(p.time_s))

    for name, depth, speed in (("deeper x1.5", 1.5, 5.0), ("deeper x2", 2.0, 5.0), ("speed x0.25", 1.0, 1.25), ("speed x4", 1.0, 20.0)):
        p = lib[name]
        assert len(p) == len(curve) and np.max(p.depth_um) == pytest.approx(depth, rel=1e-12), name
        assert np.allclose(speeds(p), speed, rtol=1e-9), name
    hold = lib["hold"]
    assert len(hold) == len(curve) + 11
    d, t = hold.depth_um, hold.time_s
    held = np.flatnonzero(np.isclose(d, 1.0))
    assert held.size == 12 and t[held[-1]] - t[held[0]] == pytest.approx(0.8, rel=1e-12)
    moving = np.abs(np.diff(d)) > 1e-12
    assert np.allclose(np.abs(np.diff(d) / np.diff(t))[moving], 5.0, rtol=1e-9)
    assert "0.8 s" in hold.description and "constant height" in hold.description
    # a hold already there is kept and lengthened; a curve that starts at its deepest has no approach
    t2, d2 = with_hold(ForceCurve(hold.time_s, hold.depth_um, np.zeros_like(hold.time_s)), 0.5)
    assert np.ptp(t2[np.isclose(d2, 1.0)]) == pytest.approx(1.3, rel=1e-12)
    with pytest.raises(ParameterError, match="starts at its deepest point"):
        with_hold(ForceCurve([0.0, 1.0, 2.0], [1.0, 0.5, 0.0], [0.0, 0.0, 0.0]), 1.0)
    with pytest.raises(ParameterError, match=r"speed_factor = -1"):
        retimed(curve, speed_factor=-1)
    with pytest.raises(ParameterError, match="hold_factor"):
        default_protocols(curve, hold_factor=0.0)


def test_a_simulated_protocol_is_the_fitted_forces_plus_the_seeded_noise():
    """``simulate_protocol`` at refinement 1 on a 0.3 um cycle of 5 points: without noise, the
    forces the diagnosis fits (``CompiledResiduals`` of ``model.residuals`` against zero forces,
    to 1e-9 relative); with noise sigma and a seed, those plus sigma x the seed's standard
    normal draws (to 1e-9 pN); the instrument's terms add in closed form (a force offset of
    12 pN and a drag of 30 pN s/um x the program's speed, to 1e-8 pN)."""
    from fitting.model import IndentationModel

    model = IndentationModel(refinement=1, max_depth_step=0.1)
    t = np.linspace(0.0, 0.12, 5)
    depth = 0.3 - np.abs(0.3 - 5.0 * t)
    protocol = Protocol("shallow", "a 0.3 um cycle", t, depth)
    values = {"G": 185.0, "mu": 31.0}
    clean = simulate_protocol(model, values, protocol)
    assert np.array_equal(clean.time_s, t) and np.array_equal(clean.depth_um, depth)
    fitted = CompiledResiduals(model.residuals(protocol.curve(), values), {**model.defaults(), **values})
    expected = np.asarray(fitted({**model.defaults(), **values}))
    assert np.max(expected) > 10.0 and np.allclose(clean.force_pN, expected, rtol=1e-9, atol=0.0)
    noisy = simulate_protocol(model, values, protocol, noise=2.0, seed=7)
    assert np.allclose(noisy.force_pN - clean.force_pN, 2.0 * np.random.default_rng(7).standard_normal(5), rtol=0.0, atol=1e-9)
    assert "seed 7" in noisy.meta["source"]
    shifted = simulate_protocol(model, {**values, "force_offset": 12.0, "drag": 30.0}, clean)
    speed = np.gradient(depth, t)
    assert np.allclose(shifted.force_pN, clean.force_pN + 12.0 + 30.0 * speed, rtol=0.0, atol=1e-8)
    with pytest.raises(ParameterError, match=r"noise = -1.0; expected a noise level >= 0 pN"):
        simulate_protocol(model, values, protocol, noise=-1.0)
    with pytest.raises(ParameterError, match="seed = 1.5"):
        simulate_protocol(model, values, protocol, seed=1.5)
    with pytest.raises(ParameterError, match="probe_compliance needs IndentationModel"):
        simulate_protocol(model, {**values, "probe_compliance": 1e-4}, protocol)
    with pytest.raises(ParameterError, match="expected a fitting.propose.Protocol or a ForceCurve"):
        simulate_protocol(model, values, np.arange(3.0))


def test_bad_inputs_are_refused():
    x, measured, residual_for, rival = _toy(lambda at: at**2)
    a, b = rival("line", ("c0", "c1")), rival("curve", ("c0", "c2"))
    far = _program("far", [1.0, 2.0, 3.0])
    with pytest.raises(ParameterError, match="at least 2"):
        rank_protocols([a], measured, [far], residual_for)
    with pytest.raises(ParameterError, match="has no fit"):
        rank_protocols([a, Candidate("none", None, 0.0, 0.0)], measured, [far], residual_for)
    with pytest.raises(ParameterError, match="at least one protocol"):
        rank_protocols([a, b], measured, [], residual_for)
    with pytest.raises(ParameterError, match="repeat"):
        rank_protocols([a, b], measured, [far, far], residual_for)
    with pytest.raises(ParameterError, match="not a Protocol"):
        rank_protocols([a, b], measured, [np.arange(3.0)], residual_for)
    with pytest.raises(ParameterError, match="time_s must increase strictly"):
        Protocol("back", "", [0.0, 2.0, 1.0], [0.0, 1.0, 0.0])
    curve = _cycle()
    with pytest.raises(ParameterError, match="no ambiguity"):
        propose_protocol(_diagnosis(()), curve)
    with pytest.raises(ParameterError, match="expected a fitting.diagnose.Ambiguity"):
        propose_protocol("contact_offset or probe_compliance", curve)
    amb = _ambiguity([a, b])
    with pytest.raises(ParameterError, match="rivals were fitted to 20"):
        propose_protocol(amb, curve)
    with pytest.raises(ParameterError, match=r"parameters \['c0', 'c1', 'c2', 'c3'\] that the model lacks"):
        propose_protocol(amb, ForceCurve(x, x, np.zeros_like(x)))
    with pytest.raises(ParameterError, match=r"noise = -1.0; expected a noise level > 0 pN"):
        propose_protocol(amb, ForceCurve(x, x, np.zeros_like(x)), noise=-1.0)


def _ambiguity(rivals, round_number=1):
    return Ambiguity(round_number, tuple(rivals), ("G", "mu"), " or ".join(c.name for c in rivals), (6.0, 1.0))


def _diagnosis(ambiguous):
    r = np.sin(np.linspace(0.0, 6.0, 20))
    fit = fit_least_squares(lambda v: v["a"] - jnp.asarray(r), {"a": 1.0}, ("a",), bounds={"a": (None, None)})
    summary = summarise(fit.residuals, np.linspace(0.0, 1.0, 20))
    return Diagnosis(fit, fit, (), ((summary, ()),), _statement((), summary.structured, ambiguous), ambiguous=tuple(ambiguous))


def test_the_command_line_prints_the_proposal_and_puts_it_in_the_json(tmp_path, monkeypatch, capsys):
    """``jaxcell diagnose --propose``: one proposal per ambiguity, after the diagnosis in the
    text and under "proposal" in the JSON, made from the diagnosis's curves, model, candidates
    and noise; without --propose none is made."""
    import fitting.diagnose
    import fitting.propose
    from jaxcell.cli import main

    x, measured, residual_for, rival = _toy(lambda at: at + jnp.maximum(at - 1.0, 0.0) ** 2)
    rivals = [rival("contact_offset", ("c0", "c1")), rival("probe_compliance", ("c0", "c2"))]
    diagnosis = _diagnosis((_ambiguity(rivals),))
    proposal = rank_protocols(rivals, measured, [_program("deeper x2", [1.0, 1.5, 2.0]), _program("speed x4", [0.2, 0.4, 0.6])],
                              residual_for)
    t = np.linspace(0.0, 0.4, 9)
    path = tmp_path / "curve.csv"
    path.write_text("time_s,depth_um,force_pN\n" + "".join(f"{a},{b},{c}\n" for a, b, c in zip(t, 1.0 - np.abs(5.0 * t - 1.0), t)))
    calls = []

    def fake_propose(ambiguity, curves, model, **kw):
        calls.append((ambiguity, curves, model, kw))
        return proposal

    monkeypatch.setattr(fitting.diagnose, "diagnose", lambda *a, **kw: diagnosis)
    monkeypatch.setattr(fitting.propose, "propose_protocol", fake_propose)
    assert main(["diagnose", str(path), "--candidates", "contact_offset,probe_compliance", "--refinement", "1"]) == 0
    assert calls == [] and "to separate" not in capsys.readouterr().out
    assert main(["diagnose", str(path), "--candidates", "contact_offset,probe_compliance", "--refinement", "1", "--propose"]) == 0
    out = capsys.readouterr().out
    ((ambiguity, curves, model, kw),) = calls
    assert ambiguity is diagnosis.ambiguous[0] and len(curves) == 1 and len(curves[0]) == 9 and model.refinement == 1
    assert kw["candidates"] == ["contact_offset", "probe_compliance"] and kw["noise"] is None
    assert "round 1: to separate contact_offset and probe_compliance, measure deeper x2" in out
    assert out.index("to separate") > out.index("Diagnosis of curve.csv")
    assert any(line.split()[:1] == ["speed"] for line in out.splitlines())
    assert main(["diagnose", str(path), "--refinement", "1", "--propose", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert [p["best"] for p in data["proposal"]] == ["deeper x2"]
    assert data["proposal"][0]["rivals"] == ["contact_offset", "probe_compliance"]
    assert data["proposal"][0]["expected_separation"] == pytest.approx(proposal.separation)
    monkeypatch.setattr(fitting.diagnose, "diagnose", lambda *a, **kw: _diagnosis(()))
    assert main(["diagnose", str(path), "--refinement", "1", "--propose", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["proposal"] == []


@pytest.mark.slow
def test_a_deeper_or_faster_cycle_separates_a_contact_offset_from_a_probe_compliance():
    """The finite-element case at refinement 1: one 1 um cycle at 5.1 um/s simulated with a
    hidden probe compliance (5e-4 um/pN) and 1% noise, fitted by a contact offset and by a
    probe compliance (each with G and mu). A repeat of the measured cycle doubles the measured
    points' separation exactly (the same rows twice, at the same noise); a deeper or a faster
    cycle, where the forces and so the compliance's give grow while the offset stays, separates
    the rivals by more (a factor over 3)."""
    from fitting.diagnose import superset_model
    from fitting.model import IndentationModel, fit_bounds

    model = IndentationModel(refinement=1, max_depth_step=0.1)
    superset = superset_model(model, ["contact_offset", "probe_compliance"])
    speed, depth = 5.1, 1.0
    t = np.linspace(0.0, 2.0 * depth / speed, 13)
    template = ForceCurve(t, depth - np.abs(depth - speed * t), np.zeros_like(t))
    values = {**superset.defaults(), "G": 185.0, "mu": 31.0}
    residual = CompiledResiduals(superset.residuals(template, values), values)
    truth = {**values, "probe_compliance": 5e-4}
    force, _ = residual.value_and_directional(truth, {"G": np.zeros(3)})
    force = np.asarray(force)
    sigma = 0.01 * float(np.max(force))
    data = force + sigma * np.random.default_rng(3).standard_normal(t.size)
    measured = ForceCurve(t, template.depth_um, data)
    fitted = residual.with_offset(data)
    start = {**values, "G": 150.0, "mu": 40.0}
    rivals = []
    for name in ("contact_offset", "probe_compliance"):
        free = ("G", "mu", name)
        fit = fit_least_squares(fitted, start, free, bounds=fit_bounds(free, start), max_steps=40)
        rivals.append(Candidate(name, fit, 0.0, 0.0))
        print(name, {n: fit.values[n] for n in free}, "rmse", fit.rmse)
    repeat = Protocol("repeat", "the measured cycle again", t, template.depth_um)
    lib = {p.name: p for p in default_protocols(measured)}
    proposal = propose_protocol(_ambiguity(rivals), measured, model, candidates=["contact_offset", "probe_compliance"],
                                protocols=[lib["deeper x2"], lib["speed x4"], repeat], noise=sigma)
    print("\n".join(proposal.report_lines()))
    scores = {s.protocol.name: s for s in proposal.ranked}
    assert all(not s.error for s in proposal.ranked)
    assert scores["repeat"].separation == pytest.approx(2.0 * proposal.measured_only, rel=1e-6)
    assert proposal.best.protocol.name in ("deeper x2", "speed x4")
    assert proposal.separation > 3.0 * scores["repeat"].separation
