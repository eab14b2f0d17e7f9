"""Compiled numerics (issue 17): the compiled forward kinematics against the interpreted VM and the
scipy reference, the generated Newton against CasADi's own ``newton``, the batch API, and the
library cache of model/compiled.py (hits, stale and corrupt libraries, races, no compiler)."""

import hashlib
import os
import threading
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from ctcr_planner.model import KinematicsError, KinematicsModel, load_robot, shared_model
from ctcr_planner.model import compiled
from ctcr_planner.model.newton import damped_newton
from ctcr_planner.model.robot import sample_configurations
from reference_bvp import reference_solve

ROBOTS = Path(__file__).resolve().parents[1] / "config" / "robots"


@pytest.fixture(scope="module", params=["two_tubes", "table1"])
def paths(request):
    """(compiled, interpreted) models of one robot."""
    robot = load_robot(ROBOTS / f"{request.param}.yaml")
    return shared_model(robot, compiled=True), shared_model(robot, compiled=False)


def test_the_default_model_is_compiled_and_the_switch_keeps_the_vm(monkeypatch):
    robot = load_robot(ROBOTS / "table1.yaml")
    assert shared_model(robot).evaluation.compiled              # a compiler is on this machine
    monkeypatch.setenv(compiled.SWITCH, "0")
    assert not shared_model(robot).evaluation.compiled
    assert "interpreted" in str(shared_model(robot).evaluation)
    monkeypatch.setenv(compiled.SWITCH, "2")
    with pytest.raises(ValueError, match="CTCR_COMPILED"):
        shared_model(robot)


def test_compiled_and_interpreted_solves_agree_and_match_scipy(paths):
    fast, vm = paths
    assert fast.evaluation.compiled and not vm.evaluation.compiled
    Y = sample_configurations(fast.robot, 25, np.random.default_rng(5))
    for i, y in enumerate(Y):
        a, b = fast.solve(y), vm.solve(y)
        assert np.abs(a.tip_position - b.tip_position).max() <= 1e-12
        assert abs(a.stability_margin - b.stability_margin) <= 1e-12
        for field in ("r", "q", "alpha", "beta", "jacobi_det", "s", "segment_ends", "tip_tangent"):
            assert np.abs(getattr(a, field) - getattr(b, field)).max() <= 1e-10, field
        assert np.abs(a.X - b.X).max() <= 1e-10
        if i < 4:   # the scipy shooting (adaptive DOP853): the model's RK4 error only
            assert np.abs(a.tip_position - reference_solve(fast.robot, y)["tip_position"]).max() < 1e-6


@pytest.mark.parametrize("name, y", [
    ("high_curvature", [0.05, 0.12, 0.0, 3.0]),            # the snapping band: 3 equilibria
    ("table1", [0.4, 0.6, 0.5, 0.5, 3.64, 3.84]),          # section 6 in metres: >= 10
])
def test_compiled_equilibria_are_those_of_the_vm(name, y):
    """The multi-start needs Newton's line search: with full steps 5 of its 121 starts converge
    (table1) instead of 42 and it finds fewer equilibria."""
    robot = load_robot(ROBOTS / f"{name}.yaml")
    fast, vm = ([(b.tip_position, b.stability_margin) for b in sorted(
        shared_model(robot, compiled=c).equilibria(y),
        key=lambda b: (round(b.stability_margin, 6), b.tip_position[0]))] for c in (True, False))
    assert len(fast) == len(vm) >= (3 if name == "high_curvature" else 10)
    for (tip_a, margin_a), (tip_b, margin_b) in zip(fast, vm):
        assert np.abs(tip_a - tip_b).max() <= 1e-10 and abs(margin_a - margin_b) <= 1e-10


def test_solve_many_is_solve_of_every_row(paths):
    fast, _ = paths
    Y = sample_configurations(fast.robot, 6, np.random.default_rng(8))
    for b, y in zip(fast.solve_many(Y), Y, strict=True):
        one = fast.solve(y)
        assert np.array_equal(b.r, one.r) and np.array_equal(b.X, one.X)
        assert b.stability_margin == one.stability_margin
    Y[2, 0] = np.nan
    with pytest.raises(KinematicsError, match="configuration 2: non-finite"):
        fast.solve_many(Y)
    with pytest.raises(KinematicsError, match="columns"):
        fast.solve_many(Y[:, :-1])
    assert fast.solve_many(np.zeros((0, Y.shape[1]))) == []


# ---- the generated Newton ---------------------------------------------------------------------

def newton_problem():
    """g(x) = (atan(x0 - 1) + 0.1 x1, x1^3 + x1 - x0): full Newton steps overshoot atan from
    |x0 - 1| > 1.4 on, so the line search decides where Newton goes."""
    x, a = ca.SX.sym("x", 2), ca.SX.sym("a")
    g = ca.vertcat(ca.atan(x[0] - a) + 0.1 * x[1], x[1] ** 3 + x[1] - x[0])
    residual = ca.Function("g", [x, a], [g])
    step = ca.Function("g_step", [x, a], [g, ca.solve(ca.jacobian(g, x), g)])
    return residual, step


@pytest.mark.parametrize("max_iter", [1, 2, 25])
def test_the_generated_newton_takes_the_steps_of_casadis_newton(tmp_path, max_iter):
    """Same iterates as CasADi's ``newton`` rootfinder (line search on), interpreted and compiled,
    after 1, 2 and 25 iterations, from starts where full steps diverge (all but the last)."""
    residual, step = newton_problem()
    reference = ca.rootfinder("reference", "newton", residual, {
        "abstol": 1e-12, "abstolStep": 1e-300, "max_iter": max_iter, "error_on_fail": False})
    ours = damped_newton(step, 1e-12, max_iter, name=f"newton_test_{max_iter}")
    built, evaluation = compiled.compile_function(ours, tmp_path)
    assert evaluation.compiled
    starts = [(-6.0, 0.0), (5.0, 2.0), (-3.0, 1.0), (2.5, 0.5), (1.2, 0.3)]
    for start in starts:
        expected = np.array(reference(start, 1.0)).ravel()
        for f in (ours, built):
            error = np.abs(np.array(f(start, 1.0)).ravel() - expected)
            assert np.all(error <= 1e-12 * (1 + np.abs(expected))), (start, error)
    if max_iter == 25:   # converged from every start, where full steps (fast_newton) do not
        full_steps = ca.rootfinder("full_steps", "fast_newton", residual, {
            "abstol": 1e-12, "abstolStep": 1e-300, "max_iter": 25, "error_on_fail": False})
        failed = [s for s in starts
                  if not np.abs(np.array(residual(full_steps(s, 1.0), 1.0))).max() < 1e-9]
        assert failed
        assert all(np.abs(np.array(residual(ours(s, 1.0), 1.0))).max() < 1e-12 for s in starts)


# ---- the library cache ------------------------------------------------------------------------

def tiny_function(factor=3.0) -> ca.Function:
    x = ca.SX.sym("x", 2)
    return ca.Function("ctcr_test_tiny", [x], [factor * ca.sin(x) + x])


def expected_tiny(x, factor=3.0):
    return factor * np.sin(x) + x


def assert_tiny_works(f):
    assert np.abs(np.array(f([0.3, -1.2])).ravel() - expected_tiny(np.array([0.3, -1.2]))).max() < 1e-15


def test_a_second_build_is_a_cache_hit_that_compiles_nothing(tmp_path):
    first, built = compiled.compile_function(tiny_function(), tmp_path)
    assert built.compiled and not built.cache_hit and built.compile_seconds > 0
    library = Path(built.detail)
    stamp = library.stat().st_mtime_ns
    second, again = compiled.compile_function(tiny_function(), tmp_path)
    assert again.cache_hit and again.detail == built.detail and again.compile_seconds == 0
    assert library.stat().st_mtime_ns == stamp
    assert_tiny_works(first)
    assert_tiny_works(second)
    other = compiled.compile_function(tiny_function(2.0), tmp_path)[1]
    assert not other.cache_hit and other.detail != built.detail    # changed code, new key


@pytest.mark.parametrize("damage", ["truncated", "stale", "no record", "garbage with record"])
def test_a_damaged_library_is_rebuilt_never_loaded(tmp_path, damage):
    library = Path(compiled.compile_function(tiny_function(), tmp_path)[1].detail)
    record = library.with_suffix(".sha256")
    if damage == "truncated":
        library.write_bytes(library.read_bytes()[:1000])
    elif damage == "stale":   # a valid library of the same name, built from other code
        stale = Path(compiled.compile_function(tiny_function(7.0), tmp_path / "other")[1].detail)
        library.write_bytes(stale.read_bytes())
    elif damage == "no record":
        record.unlink()
    else:
        library.write_bytes(b"\x7fELF not a library")
        record.write_text(f"{hashlib.sha256(library.read_bytes()).hexdigest()}  x\n")
    f, evaluation = compiled.compile_function(tiny_function(), tmp_path)
    assert not evaluation.cache_hit and evaluation.detail == str(library)
    assert_tiny_works(f)
    assert compiled.compile_function(tiny_function(), tmp_path)[1].cache_hit


def test_parallel_builds_of_one_library_compile_it_once(tmp_path):
    results = []

    def build():
        results.append(compiled.compile_function(tiny_function(), tmp_path))
    threads = [threading.Thread(target=build) for _ in range(3)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert sorted(e.cache_hit for _, e in results) == [False, True, True]
    for f, _ in results:
        assert_tiny_works(f)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".build-")]


@pytest.mark.parametrize("cc", ["/nonexistent/cc", "false"])
def test_without_a_working_compiler_the_vm_is_used_or_compilation_fails(tmp_path, monkeypatch,
                                                                        caplog, cc):
    monkeypatch.setenv("CC", cc)
    monkeypatch.setenv(compiled.CACHE_DIR, str(tmp_path))
    f = tiny_function(5.0)
    used, evaluation = compiled.evaluate(f, "auto", directory=tmp_path)
    assert used is f and not evaluation.compiled
    assert ("no C compiler" if cc.startswith("/") else "exited with") in evaluation.detail
    assert "interpreted CasADi VM" in caplog.text
    with pytest.raises(compiled.CompilationError):
        compiled.evaluate(f, "compiled", directory=tmp_path)
    with pytest.raises(compiled.CompilationError):   # and so does a model that must be compiled
        KinematicsModel(load_robot(ROBOTS / "one_tube.yaml"), substeps=3, tol=1e-11,
                        compiled=True)
    assert not list(tmp_path.glob("*.so"))


def test_the_cache_directory_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(compiled.CACHE_DIR, str(tmp_path / "a"))
    assert compiled.cache_directory() == tmp_path / "a"
    monkeypatch.delenv(compiled.CACHE_DIR)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert compiled.cache_directory() == tmp_path / "xdg" / "ctcr_planner"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert compiled.cache_directory() == Path(os.path.expanduser("~")) / ".cache" / "ctcr_planner"
