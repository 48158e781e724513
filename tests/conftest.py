"""Shared fixtures: the default character and a cache of simulations (each scenario runs once)."""

import pytest

from solver.character import default_character
from solver.push import Push
from solver.simulate import SimulationConfig, simulate


@pytest.fixture(scope="session")
def character():
    return default_character()


@pytest.fixture(scope="session")
def run(character):
    """``run(force, duration, direction, total, strategy)`` -> SimulationResult, memoised."""
    cache = {}

    def _run(force, duration=0.1, direction="forward", total=3.0, strategy="whole_body"):
        key = (force, duration, direction, total, strategy)
        if key not in cache:
            cfg = SimulationConfig(total_s=total)
            cfg.balance.strategy = strategy
            push = Push.from_heading(force, direction, start_s=0.2, duration_s=duration)
            cache[key] = simulate(character, push, cfg)
        return cache[key]

    return _run
