"""Sweeps: the durable store (a sweep killed half-way resumes to the same table), vmapped and
looped indentation sweeps giving the same numbers, the Dask path on a LocalCluster, failed cases
recorded without stopping the sweep, and the Eq. 6.10 fit recovering known constants."""

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time

import jax.numpy as jnp
import numpy as np
import pytest

from jaxcell.validate import ParameterError
from jaxcell.sweeps import (AbstractBatchedTask, DaskExecutor, IndentationSweep, Loop, ResultsStore, Vmapped,
                            fit_transit_law, grid, run_sweep)
from jaxcell.sweeps.law import transit_law

#: A cheap indentation sweep: refinement 1, five report times, probe steps of 0.1 um.
SMALL = dict(refinement=1, outputs=5, max_depth_step=0.1)


class _Square(AbstractBatchedTask):
    """A toy batched task: x -> x^2, failing for x > 2 (the runner's bookkeeping, not physics)."""

    axes = ("x",)
    x: float = 1.0

    def describe(self):
        return {"task": "square"}

    def run_case(self, params):
        x = self.full_case(params)["x"]
        if x > 2:
            raise RuntimeError(f"x = {x} is too large")
        return {"y": x * x}

    def run_batch(self, columns):
        x = np.asarray(columns["x"])
        ok = x <= 2
        return {"y": np.asarray(jnp.asarray(x) ** 2)}, ok, [None if k else "x is too large" for k in ok]

    def row_result(self, results, i):
        return {"y": float(results["y"][i])}


def test_store_records_atomically_and_refuses_another_sweep(tmp_path):
    path = str(tmp_path / "s.sqlite")
    with ResultsStore(path, {"task": "square"}) as store:
        store.record({"x": 1.0}, result={"y": 1.0})
        store.record({"x": 3.0}, error="too large")
        with pytest.raises(ValueError):
            store.record({"x": 2.0})
    with ResultsStore(path, {"task": "square"}) as store:
        assert [r["status"] for r in store.rows()] == ["done", "failed"]
        assert store.table() == [{"x": 1.0, "y": 1.0}]
    with pytest.raises(ParameterError, match="another sweep"):
        ResultsStore(path, {"task": "cube"})
    with pytest.raises(ParameterError, match="does not exist"):
        ResultsStore(str(tmp_path / "missing" / "s.sqlite"), {"task": "square"})


def test_a_store_opened_read_only_is_read_whole_and_left_untouched(tmp_path):
    path = str(tmp_path / "s.sqlite")
    with ResultsStore(path, {"task": "square"}) as store:
        store.record({"x": 1.0}, result={"y": 1.0})
    before = sorted(os.listdir(tmp_path)), open(path, "rb").read()
    with ResultsStore.read_only(path) as store:
        assert store.description == {"task": "square"} and store.table() == [{"x": 1.0, "y": 1.0}]
        with pytest.raises(ParameterError, match="read-only"):
            store.record({"x": 2.0}, result={"y": 4.0})
    assert (sorted(os.listdir(tmp_path)), open(path, "rb").read()) == before  # no journal files, no change
    with pytest.raises(ParameterError, match="does not exist"):
        ResultsStore.read_only(str(tmp_path / "nothing.sqlite"))
    with ResultsStore(path, {"task": "square"}) as writer:  # a sweep still writing: read what is committed
        writer.record({"x": 2.0}, result={"y": 4.0})
        with ResultsStore.read_only(path) as reader:
            assert [r["x"] for r in reader.table()] == [1.0, 2.0]


@pytest.mark.parametrize("executor", [Loop(), Vmapped(chunk_size=2)], ids=["loop", "vmap"])
def test_a_failed_case_is_recorded_and_the_sweep_goes_on(tmp_path, executor, capsys):
    path = str(tmp_path / "s.sqlite")
    cases = grid(x=[1.0, 3.0, 2.0])
    summary = run_sweep(_Square(), cases, path, executor=executor, progress=True)
    assert (summary.done, summary.failed, summary.skipped) == (2, 1, 0)
    assert "failed=1" in capsys.readouterr().err  # the progress bar counts failures
    with ResultsStore(path, {"task": "square"}) as store:
        rows = {r["params"]["x"]: r for r in store.rows()}
    assert rows[3.0]["status"] == "failed" and "too large" in rows[3.0]["error"]
    assert rows[2.0]["result"] == {"y": 4.0}
    again = run_sweep(_Square(), cases, path, executor=executor)
    assert (again.done, again.failed, again.skipped) == (0, 0, 3)  # resumed: nothing recomputed
    with pytest.raises(ParameterError, match="x = -1"):
        run_sweep(_Square(), [{"x": -1.0}], path)
    with pytest.raises(ParameterError, match="'y' is not one of x"):
        run_sweep(_Square(), [{"y": 1.0}], path)


def test_vmapped_and_looped_indentation_sweeps_give_the_same_numbers(tmp_path):
    """Cell radius, probe radius and G are inputs of one compiled program; three cases in chunks
    of two (the last one padded). Forces agree to 1e-8 relative."""
    task = IndentationSweep(**SMALL)
    cases = grid(G=[14.25, 40.0], cell_radius=[3.5], probe_radius=[0.8]) + [{"G": 20.0, "cell_radius": 4.0}]
    run_sweep(task, cases, str(tmp_path / "loop.sqlite"), executor=Loop())
    run_sweep(task, cases, str(tmp_path / "vmap.sqlite"), executor=Vmapped(chunk_size=2))
    with ResultsStore(str(tmp_path / "loop.sqlite"), task.describe()) as a, ResultsStore(str(tmp_path / "vmap.sqlite"), task.describe()) as b:
        loop, vmap = a.rows(), b.rows()
    assert len(loop) == len(vmap) == 3 and all(r["status"] == "done" for r in loop + vmap)
    for x, y in zip(loop, vmap):
        assert x["params"] == y["params"]
        fx, fy = np.array(x["result"]["force_pN"]), np.array(y["result"]["force_pN"])
        np.testing.assert_allclose(fy, fx, rtol=1e-8, atol=1e-8 * np.max(np.abs(fx)))
    stiff = {tuple(r["params"].values()): r["result"]["stiffness_pN_per_um"] for r in loop}
    assert stiff[(40.0, 3.5, 0.8)] > stiff[(14.25, 3.5, 0.8)]  # a stiffer cell is stiffer


def _sweep_cmd(store):
    return [sys.executable, "-m", "jaxcell.cli", "sweep", "indentation", "--executor", "loop", "--store", store,
            "--refinement", "1", "--outputs", "5", "--max-depth-step", "0.1", "--G", "10,20,30,40", "--json"]


def _done(store):
    if not os.path.exists(store):
        return 0
    try:
        with sqlite3.connect(store, timeout=5) as db:
            return db.execute("SELECT COUNT(*) FROM cases WHERE status = 'done'").fetchone()[0]
    except sqlite3.OperationalError:
        return 0


def test_a_sweep_killed_half_way_resumes_to_the_uninterrupted_table(tmp_path):
    whole, killed = str(tmp_path / "whole.sqlite"), str(tmp_path / "killed.sqlite")
    out = subprocess.run(_sweep_cmd(whole), capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["done_now"] == 4
    proc = subprocess.Popen(_sweep_cmd(killed), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 600
    while _done(killed) < 1 and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = _done(killed)
    assert 1 <= before < 4, f"kill -9 after {before} of 4 cases"
    out = subprocess.run(_sweep_cmd(killed), capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["skipped"] == before and summary["done_now"] == 4 - before
    desc = IndentationSweep(**SMALL).describe()
    with ResultsStore(whole, desc) as a, ResultsStore(killed, desc) as b:
        ta, tb = a.table(), b.table()
    assert [r["G"] for r in ta] == [r["G"] for r in tb] == [10.0, 20.0, 30.0, 40.0]
    for x, y in zip(ta, tb):
        np.testing.assert_allclose(y["force_pN"], x["force_pN"], rtol=1e-10, atol=1e-9)


def test_the_dask_path_gives_the_looped_results(tmp_path):
    pytest.importorskip("dask.distributed")
    task = IndentationSweep(**SMALL)
    cases = grid(G=[10.0, 40.0])
    run_sweep(task, cases, str(tmp_path / "loop.sqlite"), executor=Loop())
    summary = run_sweep(task, cases, str(tmp_path / "dask.sqlite"), executor=DaskExecutor(n_workers=2))
    assert (summary.done, summary.failed) == (2, 0)
    with ResultsStore(str(tmp_path / "loop.sqlite"), task.describe()) as a, ResultsStore(str(tmp_path / "dask.sqlite"), task.describe()) as b:
        for x, y in zip(a.table(), b.table()):
            assert x["G"] == y["G"]
            np.testing.assert_allclose(y["force_pN"], x["force_pN"], rtol=1e-10, atol=1e-9)


def test_the_transit_law_fit_recovers_known_constants():
    a, R = (g.ravel() for g in np.meshgrid([2.0, 10.0, 40.0], [0.625, 0.6875, 0.75, 0.85]))
    exact = transit_law(a, R, 0.35, -0.58, -6.5)
    fit = fit_transit_law(a, R, exact, start=(1.0, -1.0, -4.0))
    assert abs(fit.coefficient - 0.35) < 1e-8 and abs(fit.a_exponent + 0.58) < 1e-8 and abs(fit.R_exponent + 6.5) < 1e-7
    noisy = exact * np.exp(0.03 * np.random.default_rng(1).standard_normal(a.size))
    fit = fit_transit_law(a, R, noisy)
    for name, true in (("coefficient", 0.35), ("a_exponent", -0.58), ("R_exponent", -6.5)):
        lo, hi = fit.ci95[name]
        assert lo < true < hi, (name, lo, hi)
    with pytest.raises(ParameterError, match="at least 4"):
        fit_transit_law(a[:3], R[:3], exact[:3])


_SHARDED_SCRIPT = r"""
import jax, jax.numpy as jnp, numpy as np
from jaxcell.sweeps import AbstractBatchedTask, Vmapped, ResultsStore, grid, run_sweep
assert len(jax.local_devices()) == 2
seen = []

class Cube(AbstractBatchedTask):
    axes = ("x",)
    x: float = 1.0
    def describe(self):
        return {"task": "cube"}
    def run_case(self, params):
        return {"y": self.full_case(params)["x"] ** 3}
    def run_batch(self, columns):
        seen.append(len(columns["x"].sharding.device_set))
        y = jax.jit(jax.vmap(lambda x: x ** 3))(columns["x"])
        return {"y": np.asarray(y)}, np.ones(len(y), bool), [None] * len(y)
    def row_result(self, results, i):
        return {"y": float(results["y"][i])}

import sys
run_sweep(Cube(), grid(x=[1.0, 2.0, 3.0]), sys.argv[1], executor=Vmapped(chunk_size=1))
assert seen == [2, 2], seen  # chunks rounded up to the device count and spread over both
with ResultsStore(sys.argv[1], {"task": "cube"}) as s:
    assert [r["y"] for r in s.table()] == [1.0, 8.0, 27.0]
print("ok")
"""


def test_vmapped_chunks_are_sharded_over_several_local_devices(tmp_path):
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", _SHARDED_SCRIPT, str(tmp_path / "s.sqlite")], capture_output=True,
                         text=True, env=env, timeout=300)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


@pytest.mark.slow
def test_vmapped_and_looped_transit_sweeps_give_the_same_numbers(tmp_path):
    """Transits (G*, R*, a* varied; refinement 1, a cell of radius 1) as one vmapped march per
    chunk of two, against the host march one case at a time: where the two take the same steps,
    the same transit times to 1e-9 relative (about 1e-12 seen). The host and the compiled march
    round differently (1e-15), and an adaptive step decision that sits on its threshold can go
    either way: on this machine one case takes 111 host steps against 108 compiled (which case
    depends on the machine). Their times then differ by the march's time-discretisation error,
    4.3e-4 here; a flipped decision is allowed to change the steps by at most 5% and the time
    by at most 2e-3, at least one case must agree step for step. The throat of half the cell's radius
    degenerates the plasma mesh at this refinement; both executors record that case as failed,
    and the vmapped one names the step and the element (its partner in the chunk is unaffected)."""
    from jaxcell.sweeps import TransitSweep

    task = TransitSweep(cell_radius=1.0, mu=10.0, tension=1.0, dp_eff=0.5, capillary_factor=1.5, delta=0.05,
                        refinement=1, target_displacement=0.1)
    cases = [{"G_star": 200.0, "R_star": 0.75, "a_star": 3.0}, {"G_star": 200.0, "R_star": 0.5, "a_star": 2.0},
             {"G_star": 400.0, "R_star": 0.8, "a_star": 4.0}]
    run_sweep(task, cases, str(tmp_path / "loop.sqlite"), executor=Loop())
    run_sweep(task, cases, str(tmp_path / "vmap.sqlite"), executor=Vmapped(chunk_size=2))
    with ResultsStore(str(tmp_path / "loop.sqlite"), task.describe()) as a, ResultsStore(str(tmp_path / "vmap.sqlite"), task.describe()) as b:
        loop, vmap = a.rows(), b.rows()
    loop, vmap = ({r["params"]["R_star"]: r for r in rows} for rows in (loop, vmap))
    assert {k: r["status"] for k, r in loop.items()} == {k: r["status"] for k, r in vmap.items()} == {
        0.75: "done", 0.5: "failed", 0.8: "done"}
    same_steps = 0
    for x, y in zip(loop.values(), (vmap[k] for k in loop)):
        assert x["params"] == y["params"]
        if x["status"] == "done":
            a, b = x["result"], y["result"]
            print("T*", a["T_star"], b["T_star"], "steps", a["steps"], b["steps"])
            if a["steps"] == b["steps"]:
                same_steps += 1
                assert b["T_star"] == pytest.approx(a["T_star"], rel=1e-9)
            else:
                assert abs(b["steps"] - a["steps"]) <= 0.05 * a["steps"]
                assert b["T_star"] == pytest.approx(a["T_star"], rel=2e-3)
            assert abs(b["volume_change"]) < 1e-8
    assert same_steps >= 1
    assert "degenerated" in loop[0.5]["error"] and "degenerated" in vmap[0.5]["error"]
    assert "coupled step" in vmap[0.5]["error"] and "element" in vmap[0.5]["error"]
