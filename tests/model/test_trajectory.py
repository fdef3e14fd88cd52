"""The reference circle of eq. 37 against its closed form and finite differences."""

import numpy as np

from auvcosim.model.trajectory import Trajectory, circle


def test_default_is_the_papers_circle():
    traj = Trajectory()
    for t in (0.0, 0.7, 3.1):
        traj.time = t
        traj._y = None
        y = traj.outputs()
        np.testing.assert_allclose(y[:4], [10 * np.sin(t), 10 * np.cos(t), 10.0, np.pi / 3],
                                   atol=1e-14)


def test_derivatives_match_finite_differences():
    t = np.linspace(0.1, 5, 50)
    step = 1e-5
    kw = dict(radius=3.0, omega=0.7, x_center=1.0, y_center=-2.0, depth=5.0, heading=0.2)
    pos, vel, acc = circle(t, **kw)
    pp, _, _ = circle(t + step, **kw)
    pm, _, _ = circle(t - step, **kw)
    np.testing.assert_allclose(vel, (pp - pm) / (2 * step), atol=1e-7)
    np.testing.assert_allclose(acc, (pp - 2 * pos + pm) / step**2, atol=1e-3)


def test_core_outputs_are_the_vectorised_circle():
    shape = dict(radius=3.0, omega=0.7, x_center=1.0, y_center=-2.0, depth=5.0, heading=0.2)
    traj = Trajectory(shape)
    for t in (0.0, 1.3, 7.9):
        traj.time, traj._y = t, None
        np.testing.assert_allclose(traj.outputs(), np.concatenate(circle(t, **shape)),
                                   rtol=1e-15, atol=1e-15)


def test_time_follows_the_steps():
    traj = Trajectory()
    traj.do_step(0.0, 0.5)
    np.testing.assert_allclose(traj.outputs()[0], 10 * np.sin(0.5))
