"""The separating experiment closed on a finite-element case (slow): the one-cycle diagnosis
reports an ambiguity, the proposal names the protocol, and the joint diagnosis of the measured
and the proposed curve, simulated under the true model, resolves it
(benchmarks/studies/separating_experiment.py runs the same case with its numbers)."""

import numpy as np
import pytest

from fitting import ForceCurve
from fitting.diagnose import diagnose
from fitting.model import IndentationModel
from fitting.propose import Protocol, default_protocols, propose_protocol, simulate_protocol

CANDIDATES = ["contact_offset", "probe_compliance"]


@pytest.mark.slow
def test_the_proposed_curve_resolves_a_probe_compliance_from_a_contact_offset():
    """A 1 um cycle at 5.1 um/s, 37 points, simulated at refinement 1 (the fit mesh, so no mesh
    correction) with a hidden probe compliance of 5e-4 um/pN (G 185 Pa, mu 31 Pa s) and 1%
    noise (seed 3). The compliance's signal on one cycle is 0.84 noise variances a point once
    G has absorbed what it can (11 on 13 points, below the BIC threshold of 10 with the noise
    drawn); on 37 both rivals pass the threshold and tie: the diagnosis reports the ambiguity
    with both. Fits of up to 100 steps: along the ridge of G and the compliance 40 do not
    converge. The proposal's best is a deeper or a faster cycle, ranked above a
    repeat of the measured one; that curve, simulated under the true model (noise seed 4),
    diagnosed with the measured one adds the probe compliance and reports no ambiguity, its G
    within 15% of the truth."""
    model = IndentationModel(refinement=1, max_depth_step=0.1)
    truth_model = IndentationModel(refinement=1, max_depth_step=0.1, compliant_probe=True)
    truth = {"G": 185.0, "mu": 31.0, "probe_compliance": 5e-4}
    t = np.linspace(0.0, 2.0 / 5.1, 37)
    repeat = Protocol("repeat", "the measured cycle again", t, 1.0 - np.abs(1.0 - 5.1 * t))
    clean = simulate_protocol(truth_model, truth, repeat)
    sigma = 0.01 * float(np.max(clean.force_pN))
    measured = ForceCurve(t, repeat.depth_um, clean.force_pN + sigma * np.random.default_rng(3).standard_normal(t.size))
    settings = dict(model=model, values={"G": 150.0, "mu": 40.0}, candidates=CANDIDATES, mesh_correction=False, max_effects=1,
                    max_steps=100)

    one = diagnose([measured], noise=[sigma], **settings)
    print("\n".join(one.report_lines()))
    assert one.added == () and len(one.ambiguous) == 1
    assert {c.name for c in one.ambiguous[0].rivals} == set(CANDIDATES)

    proposal = propose_protocol(one, measured, model, candidates=CANDIDATES, noise=sigma, protocols=default_protocols(measured) + (repeat,))
    print("\n".join(proposal.report_lines()))
    names = [s.protocol.name for s in proposal.ranked]
    assert proposal.best.protocol.name.startswith("deeper") or proposal.best.protocol.name == "speed x4"
    assert names.index("repeat") > 0 and not any(s.error for s in proposal.ranked)

    new = simulate_protocol(truth_model, truth, proposal.best.protocol, noise=sigma, seed=4)
    joint = diagnose([measured, new], noise=[sigma, sigma], **settings)
    print("\n".join(joint.report_lines()))
    assert joint.added == ("probe_compliance",) and joint.ambiguous == ()
    assert joint.after.values["G"] == pytest.approx(185.0, rel=0.15)
