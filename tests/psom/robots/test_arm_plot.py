"""The arm's stroboscopic figure: every drawn arm and path point lies inside the view."""

import numpy as np

from psom.robots import arm, arm_plot


def _drawn_limits(theta, path):
    plt = arm_plot._pyplot()
    fig = plt.figure()
    ax = fig.add_subplot(projection="3d")
    arm_plot.draw_track(ax, theta, path)
    lims = np.array([ax.get_xlim(), ax.get_ylim(), ax.get_zlim()])
    plt.close(fig)
    return lims


def _theta(n=12):
    return np.random.default_rng(0).uniform(arm.LIMITS[:, 0], arm.LIMITS[:, 1], (n, 4))


def test_default_arm_keeps_the_readme_view():
    theta = arm.HOME + np.radians([[0, 0, 0, 0], [20, 10, 0, -20], [-20, -20, 10, 0]])  # well inside the box
    np.testing.assert_allclose(_drawn_limits(theta, arm.forward(theta)), arm_plot.VIEW_BOX)


def test_a_larger_arm_is_not_cut_off(monkeypatch):
    # the view was fixed at the default arm's 0.7 m box: an arm of twice the link lengths left it
    monkeypatch.setattr(arm, "LINKS_M", tuple(2 * v for v in arm.LINKS_M))
    theta = _theta()
    pts = np.vstack([arm.joint_points(theta).reshape(-1, 3), arm.forward(theta) + 0.05])
    lims = _drawn_limits(theta, pts[-len(theta):])
    assert np.all(lims[:, 0] <= pts.min(axis=0)) and np.all(lims[:, 1] >= pts.max(axis=0))
    spans = lims[:, 1] - lims[:, 0]
    np.testing.assert_allclose(spans, spans[0])   # a cube: the figure's 1:1:1 box aspect shows true shapes
