"""Compile the dynamics kernels once before any test, so no test's time-outs include numba's first compile
(about a minute on a fresh machine; cached on disk afterwards)."""

from __future__ import annotations


def pytest_sessionstart(session) -> None:
    from xsf_sitl.dynamics.simulation import Simulation
    from xsf_sitl.vehicle import default_vehicle_path, load_vehicle

    vehicle = load_vehicle(default_vehicle_path())
    for model in ("flexible", "rigid"):
        Simulation(vehicle, model).step([0.0] * 4, [0.0, 0.0], 0.004)
