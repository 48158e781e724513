"""The motion picture's stick-figure strip: the frames it draws."""

import numpy as np

from solver.plot import strip_frames


def test_strip_spans_the_push_to_rest_every_0_08_s(run):
    """Fig. 8's motion (3 s): the strip starts one figure before the push, on a grid through its
    first frame, ends once the CoM has been slower than 0.05 m/s for 0.3 s (the still end left
    out), a figure every 0.08 s (the paper's, and the feet-planted issue's)."""
    motion = run(300.0, 0.1).motion
    dt = motion.dt
    frames = strip_frames(motion)
    k_push = int(np.flatnonzero(np.linalg.norm(motion.push_force, axis=1) > 0)[0])
    assert frames[0] == k_push - round(0.08 / dt)
    assert k_push in frames and frames[2] == k_push + round(0.08 / dt)  # two figures while pushed
    speed = np.linalg.norm(np.diff(motion.com, axis=0), axis=1) / dt
    k_rest = int(np.flatnonzero(speed > 0.05)[-1]) + 1 + round(0.3 / dt)
    assert frames[-1] <= k_rest < frames[-1] + round(0.08 / dt)
    assert k_rest < len(motion.time) - 1  # the still end is left out
    assert set(np.diff(frames).tolist()) == {round(0.08 / dt)}
