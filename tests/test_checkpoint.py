"""Checkpoints of a diagnosis (``fitting.checkpoint``): an interrupted diagnosis resumes
from its file without refitting what it finished, and ends with exactly the numbers of an
uninterrupted run."""

import json

import numpy as np
import pytest

from jaxcell import ParameterError


def test_fit_results_survive_the_file_exactly():
    from fitting.checkpoint import decode_fit, encode_fit
    from fitting.fit import FitResult

    res = FitResult({"G": 185.00000000000003, "mu": 1.0 / 3.0}, {"G": 0.1, "mu": float("nan")}, {"G": (1.0, 2.0), "mu": (0.2, 0.4)},
                    np.array([[1.0, -0.5], [-0.5, 1.0]]), ("G", "mu"), 4.2, 4.5, 7, np.array([0.1, -np.inf, 1e-300]), False,
                    "a message", float("inf"), np.zeros((0, 2)), starts=(({"G": 1.5}, np.float64(2.5), True),))
    back = decode_fit(json.loads(json.dumps(encode_fit(res))))
    assert back.values == res.values and back.free == res.free and back.ci95 == res.ci95
    assert np.isnan(back.stderr["mu"]) and back.cost == float("inf") and back.jacobian.shape == (0, 2)
    assert back.starts == (({"G": 1.5}, 2.5, True),)
    np.testing.assert_array_equal(back.residuals, res.residuals)
    np.testing.assert_array_equal(back.correlation, res.correlation)
    assert (back.iterations, back.converged, back.message) == (7, False, "a message")


def test_the_fingerprint_sees_array_values_inside_models():
    import jax.numpy as jnp

    from fitting.checkpoint import fingerprint
    from fitting.model import IndentationModel
    from jaxcell import Sphere

    def sphere(r):
        return IndentationModel(probe=Sphere(jnp.asarray(r), 9.0))

    assert fingerprint(sphere(3.0)) == fingerprint(sphere(3.0))
    assert fingerprint(sphere(3.0)) != fingerprint(sphere(3.5))  # repr() shows only f64[] for both
    assert fingerprint({"G": 1.0}, [np.zeros(3)]) != fingerprint({"G": 1.0}, [np.zeros(4)])


class _Interrupt(BaseException):
    """Stands for Ctrl-C (not an ``Exception``, so the diagnosis does not score it out)."""


@pytest.mark.slow
def test_an_interrupted_diagnosis_resumes_without_refitting_and_ends_as_an_uninterrupted_one(tmp_path, monkeypatch):
    """A refinement-1 diagnosis with the default (per-candidate) mesh correction and two
    candidates, stopped after its screens, then resumed from its checkpoint: the resumed run
    makes only the full fits (counted), and its result equals an uninterrupted run's exactly
    (values, scores, residuals)."""
    import fitting.diagnose as diag
    from fitting import ForceCurve
    from fitting.model import IndentationModel

    t = np.linspace(0.0, 2.0 / 5.1, 9)
    depth = 1.0 - np.abs(5.1 * t - 1.0)
    model = IndentationModel(refinement=1, max_depth_step=0.1)
    v = {**model.defaults(), "G": 185.0, "mu": 31.0}
    force = np.asarray(model.simulator(ForceCurve(t, depth, np.zeros_like(t)), v)(v))
    noisy = force + 0.01 * force.max() * np.random.default_rng(3).standard_normal(t.size) + 8.0  # a hidden offset
    curve = ForceCurve(t, depth, noisy)
    kwargs = dict(model=model, values={"G": 150.0, "mu": 40.0}, candidates=["force_baseline", "contact_offset"], screen_steps=2,
                  full_fits=1, max_effects=1)
    reference = diag.diagnose(curve, **kwargs)

    path = tmp_path / "diagnosis.ckpt.json"

    def stop_after_the_screens(msg):
        if "screened contact_offset" in msg:
            raise _Interrupt

    with pytest.raises(_Interrupt):
        diag.diagnose(curve, checkpoint=path, progress=stop_after_the_screens, **kwargs)
    kept = json.loads(path.read_text())["entries"]
    assert set(kept) == {"base", "base/screen/force_baseline", "base/screen/contact_offset"}

    calls = []
    real = diag.fit_least_squares
    monkeypatch.setattr(diag, "fit_least_squares", lambda r, start, free, **k: calls.append((free, k["max_steps"])) or
                        real(r, start, free, **k))
    resumed = diag.diagnose(curve, checkpoint=path, **kwargs)
    # only full fits (40 steps, or 0 in a line search) with a candidate's parameter: no base fit, no screen
    assert calls and all(len(free) > 2 and steps in (0, 40) for free, steps in calls)
    full = {f"base/full/{c.name}" for c in reference.rounds[0][1] if c.fully_fitted}
    assert len(full) == 1 and set(json.loads(path.read_text())["entries"]) == set(kept) | full

    assert resumed.added == reference.added
    for a, b in ((resumed.before, reference.before), (resumed.after, reference.after)):
        assert a.values == b.values
        np.testing.assert_array_equal(a.residuals, b.residuals)
    np.testing.assert_array_equal(resumed.mesh_correction, reference.mesh_correction)
    assert [(c.name, c.bic, c.cv_rmse) for c in resumed.rounds[0][1]] == [(c.name, c.bic, c.cv_rmse) for c in reference.rounds[0][1]]

    calls.clear()
    again = diag.diagnose(curve, checkpoint=path, **kwargs)  # finished: nothing is fitted
    assert calls == [] and again.after.values == reference.after.values

    # allowed more effects, the same checkpoint is resumed, not refused: ``max_effects`` only
    # decides whether another round starts, so round 1 comes from the file unchanged
    calls.clear()
    longer = diag.diagnose(curve, checkpoint=path, **{**kwargs, "max_effects": 2})
    assert not reference.added and calls == []  # nothing added: no second round, nothing refitted
    assert [(c.name, c.bic) for c in longer.rounds[0][1]] == [(c.name, c.bic) for c in reference.rounds[0][1]]
    assert longer.after.values == reference.after.values


def test_a_checkpoint_of_another_diagnosis_is_refused_and_a_failed_write_stops_the_run(tmp_path):
    from fitting.checkpoint import CheckpointError, FitStore, code_version

    assert code_version() == code_version() and len(code_version()) == 64

    path = tmp_path / "c.json"
    FitStore(path, "a").put("base", {"x": 1})
    assert FitStore(path, "a").get("base") == {"x": 1}
    with pytest.raises(ParameterError, match="checkpoint = .*different run"):
        FitStore(path, "b")
    with pytest.raises(ParameterError, match="folder .* does not exist"):
        FitStore(tmp_path / "missing" / "c.json", "a")
    (tmp_path / "gone").mkdir()
    store = FitStore(tmp_path / "gone" / "c.json", "a")
    (tmp_path / "gone").rmdir()
    with pytest.raises(CheckpointError, match="cannot be written"):  # not an Exception the diagnosis scores out as a candidate's
        store.put("base", {"x": 1})
    path.write_text("{not json")
    with pytest.raises(ParameterError, match="cannot be read"):
        FitStore(path, "a")
