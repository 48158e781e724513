"""BLAS runs on one thread while a simulation runs, and the caller's setting comes back."""

from dataclasses import dataclass, field

import numpy as np
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from solver.character import default_character
from solver.push import Push
from solver.simulate import SimulationConfig, simulate
from solver.stepping import StepConfig, simulate_stepping
from solver.threads import single_threaded_blas


def blas_threads() -> list[int]:
    return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]


@dataclass(frozen=True)
class ProbePush(Push):
    """A push that notes the BLAS thread counts the first time the controller asks for it."""

    seen: list = field(default_factory=list, compare=False)

    def force_at(self, t: float) -> np.ndarray:
        if not self.seen:
            self.seen.append(blas_threads())
        return super().force_at(t)


@pytest.fixture
def two_threads():
    """Every BLAS library at two threads, so one thread is a change (OpenBLAS defaults to a
    thread per core, and CI machines have two)."""
    if not blas_threads():
        pytest.skip("no BLAS library loaded")
    with threadpool_limits(limits=2, user_api="blas"):
        if not all(n == 2 for n in blas_threads()):
            pytest.skip("BLAS cannot run two threads here")
        yield


def test_decorator_limits_and_restores(two_threads):
    inside = single_threaded_blas(blas_threads)()
    assert inside and all(n == 1 for n in inside)
    assert all(n == 2 for n in blas_threads())


def test_decorator_restores_after_an_error(two_threads):
    @single_threaded_blas
    def fail():
        raise ValueError("boom")

    with pytest.raises(ValueError, match="boom"):
        fail()
    assert all(n == 2 for n in blas_threads())


@pytest.mark.parametrize("stepping", [False, True])
def test_simulations_run_single_threaded(two_threads, stepping):
    ch = default_character()
    push = ProbePush(body="thorax", force_world=(60.0, 0.0, 0.0), start_s=0.0, duration_s=0.05)
    cfg = SimulationConfig(total_s=0.05)
    if stepping:
        simulate_stepping(ch, push, cfg, StepConfig(timing="immediate"))
    else:
        simulate(ch, push, cfg)
    assert push.seen and all(n == 1 for n in push.seen[0])
    assert all(n == 2 for n in blas_threads())
