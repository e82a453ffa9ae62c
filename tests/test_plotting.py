"""Plot helpers run on Agg and put the given data on the axes."""
import matplotlib

matplotlib.use("Agg")
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import pytest

from analysis import plotting


@pytest.fixture(autouse=True)
def _close():
    yield
    plt.close("all")


def test_plot_vacf_line_and_band():
    t = np.linspace(0, 5, 30)
    c = np.exp(-t)
    ax = plotting.plot_vacf(jnp.asarray(t), jnp.asarray(c), error=0.01 * np.ones(30), label="α=1")
    line = ax.get_lines()[0]
    np.testing.assert_allclose(line.get_xdata(), t)
    np.testing.assert_allclose(line.get_ydata(), c)
    assert len(ax.collections) == 1  # the error band
    assert ax.get_legend() is not None and "C_{vv}" in ax.get_ylabel()


def test_plot_on_given_axes():
    fig, ax = plt.subplots()
    out = plotting.plot_temperature([0, 1, 2], [0.5, 0.7, 0.6], ax=ax, steady=0.6)
    assert out is ax
    np.testing.assert_allclose(ax.get_lines()[0].get_ydata(), [0.5, 0.7, 0.6])
    np.testing.assert_allclose(ax.get_lines()[1].get_ydata(), [0.6, 0.6])
    fig.canvas.draw()


def test_plot_log_vacf_drops_nonpositive_and_draws_enskog():
    t = np.array([0.0, 0.5, 1.0, 1.5])
    c = np.array([1.0, np.exp(-1.0), -0.01, np.exp(-3.0)])
    ax = plotting.plot_log_vacf(t, c, omega1=2.0)
    data, enskog = ax.get_lines()
    np.testing.assert_allclose(data.get_xdata(), [0.0, 1.0, 3.0])
    np.testing.assert_allclose(data.get_ydata(), [0.0, 1.0, 3.0])
    np.testing.assert_allclose(enskog.get_ydata(), [0, 3.0])


def test_plot_msd_with_fit():
    t = np.arange(10.0)
    m = 6 * 0.2 * t + 0.1
    ax = plotting.plot_msd(t, m, fit=(1.2, 0.1), error=np.full(10, 0.05))
    np.testing.assert_allclose(ax.get_lines()[0].get_ydata(), m)
    np.testing.assert_allclose(ax.get_lines()[1].get_ydata(), 1.2 * t + 0.1)


def test_plot_theory_comparison_errorbars():
    alpha = np.array([0.5, 0.7, 0.9, 1.0])
    ratio = np.array([1.3, 1.15, 1.05, 1.0])
    err = np.array([0.05, 0.04, 0.02, 0.01])
    ax = plotting.plot_theory_comparison(alpha, ratio, err, label="n*=0.5",
                                         theory=(np.linspace(0.5, 1, 6), np.ones(6)))
    line = ax.get_lines()[0]
    np.testing.assert_allclose(line.get_xdata(), alpha)
    np.testing.assert_allclose(line.get_ydata(), ratio)
    # the error bar segments span ratio ± err
    segs = [c for c in ax.collections if hasattr(c, "get_segments")][0].get_segments()
    np.testing.assert_allclose([s[1][1] - s[0][1] for s in segs], 2 * err)
    assert ax.get_xlabel() == r"$\alpha$"
