"""The CBF safety filter ([avoidance] method = "cbf" / "virtual_force+cbf"): its QP against a real
solver (Clarabel, from PyPI) on random instances, its braking when the QP is infeasible, and the
guarantee on generated fields where the virtual force collides or gets stuck: every run's least
clearance over every plant step (the engine's metric) stays >= 0."""

from __future__ import annotations

import math

import clarabel
import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import nnls

from conftest import EXPERIMENTS
from rvzcli.config.experiment import load_raw, parse_experiment_data
from rvzcli.control import safety_filter
from rvzcli.control.qp import INFEASIBLE, project
from rvzcli.core.shapes import surface
from rvzcli.core.shapes.row import obstacle_rows
from rvzcli.core.world import Obstacle
from rvzcli.engine.loop import simulate
from rvzcli.engine.metrics import Termination

SETTINGS = clarabel.DefaultSettings()
SETTINGS.verbose = False


def clarabel_projection(A: np.ndarray, b: np.ndarray, u: np.ndarray) -> tuple[str, np.ndarray]:
    """min |x - u|^2 s.t. A x >= b by Clarabel: P = 2 I, q = -2 u; -A x + s = -b, s >= 0."""
    solver = clarabel.DefaultSolver(sp.csc_matrix(2 * np.eye(3)), -2 * u, sp.csc_matrix(-A), -b,
                                    [clarabel.NonnegativeConeT(len(b))], SETTINGS)
    solution = solver.solve()
    return str(solution.status), np.array(solution.x)


def random_instance(rng: np.random.Generator, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    m = int(rng.integers(1, 16))
    A = rng.normal(size=(m, 3))
    if k % 2:
        A[:, 2] = 0.0  # planar, as the UGV's constraints
    u = 3.0 * rng.normal(size=3)
    if k % 3 == 0:
        b = rng.normal(size=m)  # often infeasible
    else:  # feasible by construction (some constraints active at a point x_f, when k % 5 == 0)
        b = A @ rng.normal(size=3) - rng.exponential(size=m) * (k % 5 != 0)
    return A, b, u


def test_qp_is_the_exact_projection_and_agrees_with_clarabel():
    rng = np.random.default_rng(2026)
    feasible = infeasible = 0
    for k in range(1000):
        A, b, u = random_instance(rng, k)
        status, x0, x1, x2, active = project(A, b, len(b), *u)
        ref_status, ref = clarabel_projection(A, b, u)
        if status == INFEASIBLE:
            assert "Infeasible" in ref_status, k
            infeasible += 1
            continue
        assert ref_status == "Solved", k
        x = np.array([x0, x1, x2])
        assert np.max(b - A @ x) <= 1e-9  # feasible
        on = np.abs(A @ x - b) <= 1e-9  # KKT: x - u = A_on^T lambda with lambda >= 0 (NNLS residual 0)
        residual = nnls(A[on].T, x - u)[1] if on.any() else np.linalg.norm(x - u)
        assert residual <= 1e-8 and active <= min(3, on.sum())
        assert np.max(np.abs(x - ref)) <= 1e-4  # Clarabel's own accuracy (interior point, tol 1e-8)
        assert np.sum((x - u) ** 2) <= np.sum((ref - u) ** 2) + 1e-6
        feasible += 1
    assert feasible > 500 and infeasible > 100


def test_infeasible_filter_brakes():
    # two spheres closing in on the vehicle from both sides at 1 m/s: no command keeps both h >= 0
    rows = obstacle_rows([Obstacle((-1.0, 0.0, 0.0), 0.5, velocity_m_s=(1.0, 0.0, 0.0)),
                          Obstacle((1.0, 0.0, 0.0), 0.5, velocity_m_s=(-1.0, 0.0, 0.0))])
    ux, uy, did = safety_filter.filter_ugv(0.0, 0.0, rows, 0.2, 1.0, 0.3, 0.1)
    assert (ux, uy, did) == (0.0, 0.0, safety_filter.INFEASIBLE)
    *a, did = safety_filter.filter_uav(0.0, 0.0, 0.0, 0.5, -0.2, 0.1, rows, 0.2, 1.0, 2.0, 2.0, 1.0, 0.0, 0.0)
    assert did == safety_filter.INFEASIBLE and a == pytest.approx([-1.0, 0.4, -0.2])
    still = obstacle_rows([Obstacle((-1.0, 0.0, 0.0), 0.5), Obstacle((1.0, 0.0, 0.0), 0.5)])
    ux, uy, did = safety_filter.filter_ugv(0.0, 0.0, still, 0.2, 1.0, 2.0, 0.0)  # towards the right one
    d = 1.0 - 0.5 - 0.2
    assert did == safety_filter.CHANGED and ux == pytest.approx(1.0 * d) and uy == 0.0  # n . u = -alpha h


def field(preset: str, seed: int, density: float, method: str) -> object:
    raw = load_raw((EXPERIMENTS / "scenario1.toml").read_text())
    raw.pop("obstacles")
    raw["field"] = {"preset": preset, "seed": seed, "density_per_m2": density}
    raw["avoidance"]["method"] = method
    raw["sim"].update(duration_s=200.0, stuck_after_s=10.0)
    return parse_experiment_data(raw, f"{preset}-{seed}")


# fields of `rvz environments` where the virtual force collides (forest seeds 100, 104 with consensus)
# or gets stuck (the wall, and forest 104 with joint)
HARD = [("forest", 100, 0.3), ("forest", 104, 0.3), ("wall-with-gap", 100, 0.1)]


@pytest.mark.parametrize(("preset", "seed", "density"), HARD)
def test_cbf_keeps_every_clearance_where_the_virtual_force_fails(preset: str, seed: int, density: float):
    failed = [simulate(field(preset, seed, density, "virtual_force"), c).metrics.termination
              for c in ("consensus", "joint")]
    assert any(t in (Termination.COLLISION, Termination.STUCK) for t in failed)
    for method in ("cbf", "virtual_force+cbf"):
        exp = field(preset, seed, density, method)
        for controller in ("consensus", "joint", "leader_follower"):  # every plug-in gets the filter
            result = simulate(exp, controller)
            m = result.metrics
            assert m.termination is not Termination.COLLISION
            least = min(*m.min_clearance_ugv_m, *m.min_clearance_uav_m)  # over every plant step
            assert least >= 0.0, (method, controller, least)
            assert m.safety_filter[1] == m.safety_filter[3] == 0  # never infeasible here
            ts = np.asarray(result.timeseries)  # and from the ticks' positions, h = d - margin
            rows = obstacle_rows(exp.obstacles)
            h = min(surface.distance(row, r[4], r[5], 0.0)[0] for row in rows for r in ts[::25])
            assert h - exp.avoidance.cbf_margin_m >= -0.01 and math.isfinite(h)


def test_environments_study_rows_and_rates(tmp_path):
    from rvzcli.studies import environments as study
    from rvzcli.studies.sweep import serial_backend

    settings = study.StudySettings(EXPERIMENTS / "scenario1.toml", duration_s=20.0)
    rows = study.run_study(tmp_path, settings, [study.FieldCase(0, "wall-with-gap", 0.1, 100)], serial_backend)
    assert len(rows) == len(study.METHODS) * len(study.CONTROLLERS) == len(study.read_rows(tmp_path / "runs.csv"))
    assert {r["method"] for r in rows} == set(study.METHODS) and all(r["obstacles"] == 2 for r in rows)
    rates = study.rate_rows(rows)
    assert len(rates) == 6 and all(abs(sum(r[3:8]) - 100.0) < 1e-6 for r in rates)
    filtered = [r for r in rows if r["method"] != "virtual_force"]
    assert all(r["min_clearance_m"] >= 0.0 for r in filtered)  # the filter's runs: never inside an obstacle
