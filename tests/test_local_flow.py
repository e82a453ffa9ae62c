"""Local flow subtraction (Sec. III, cell and Fourier Eqs. 17–18) and the shear-mode diagnostic."""
import warnings

import numpy as np
import pytest

from analysis.local_flow import (
    SHEAR_WARN_RATIO,
    cell_flow,
    cell_relative_velocity,
    check_shear_modes,
    fourier_flow,
    fourier_relative_velocity,
    kinetic_temperature,
    relative_velocity,
    shear_mode_energy,
    shear_mode_ratios,
    smallest_wavevectors,
)

L = 8.0


def lattice(n_side, box=L, offset=0.37):
    g = (np.arange(n_side) + offset) * box / n_side
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)


def shear(r, amplitude, box=L):
    u = np.zeros_like(r)
    u[..., 0] = amplitude * np.sin(2 * np.pi * r[..., 1] / box)
    return u


def test_smallest_wavevectors():
    k = np.asarray(smallest_wavevectors(3, L))
    np.testing.assert_allclose(k, 2 * np.pi / L * np.eye(3))


def test_uniform_flow_removed_by_both_methods():
    rng = np.random.default_rng(20)
    r = rng.uniform(0, L, (5, 300, 3))  # 5 samples
    U = np.broadcast_to(np.array([0.7, -1.2, 2.0]), r.shape)
    np.testing.assert_allclose(np.asarray(cell_relative_velocity(r, U, L)), 0.0, atol=1e-13)
    np.testing.assert_allclose(np.asarray(fourier_relative_velocity(r, U, L, projection="lstsq")), 0.0,
                               atol=1e-12)
    rl = lattice(6)
    Ul = np.broadcast_to(np.array([0.7, -1.2, 2.0]), rl.shape)
    np.testing.assert_allclose(np.asarray(fourier_relative_velocity(rl, Ul, L)), 0.0, atol=1e-12)
    # the paper's plain sum on random positions: O(1/√N) leakage into the k ≠ 0 modes
    res = np.asarray(fourier_relative_velocity(r, U, L))
    assert np.sqrt(np.mean(res**2)) < 4 * np.sqrt(2 * 3 / 300) * np.linalg.norm(U[0, 0])
    # without the k = 0 term (Eq. 17 literally) a lattice keeps the uniform flow intact
    np.testing.assert_allclose(np.asarray(fourier_relative_velocity(rl, Ul, L, include_uniform=False)),
                               Ul, atol=1e-12)


def test_shear_wave_reproduced_exactly_in_amplitude():
    rl = lattice(8)
    u = shear(rl, 1.7)
    np.testing.assert_allclose(np.asarray(fourier_flow(rl, u, L)), u, atol=1e-12)
    # same along z with a cosine profile, and the lstsq projection at random positions
    rng = np.random.default_rng(21)
    r = rng.uniform(0, L, (400, 3))
    w = np.zeros_like(r)
    w[:, 1] = 0.9 * np.cos(2 * np.pi * r[:, 2] / L)
    np.testing.assert_allclose(np.asarray(fourier_flow(r, w, L, projection="lstsq")), w, atol=1e-12)
    # the paper's sum at random positions reproduces the amplitude to O(1/√N)
    amp = np.asarray(fourier_flow(r, w, L))[:, 1] @ np.cos(2 * np.pi * r[:, 2] / L) / np.sum(
        np.cos(2 * np.pi * r[:, 2] / L) ** 2)
    assert amp == pytest.approx(0.9, abs=4 * 0.9 * np.sqrt(2 / 400))


@pytest.mark.parametrize("projection", ["sum", "lstsq"])
def test_shear_plus_noise_leaves_thermal_part(projection):
    rng = np.random.default_rng(22)
    nb, N, T = 10, 4000, 0.5
    r = rng.uniform(0, L, (nb, N, 3))
    noise = rng.normal(scale=np.sqrt(T), size=(nb, N, 3))
    rel = fourier_relative_velocity(r, noise + shear(r, 1.5), L, projection=projection)
    t_rem = float(np.mean(kinetic_temperature(rel)))
    t_noise = float(np.mean(kinetic_temperature(noise)))
    # removing d(2d+1) modes of N·d lowers a thermal T by (2d+1)/N
    expected = t_noise * (1 - 7 / N)
    stat = T * np.sqrt(2 / (nb * N * 3))
    assert abs(t_rem - expected) < 4 * stat
    assert float(np.mean(kinetic_temperature(noise + shear(r, 1.5)))) > T + 0.3  # the wave was there


def test_cell_method_counts_and_thermal_loss():
    rng = np.random.default_rng(23)
    nb, N, T, m = 10, 2700, 0.5, 3
    r = rng.uniform(0, L, (nb, N, 3))
    v = rng.normal(scale=np.sqrt(T), size=(nb, N, 3))
    u = np.asarray(cell_flow(r, v, L, m=m))
    # literal cell means for one sample
    idx = np.clip((r[0] / L * m).astype(int), 0, m - 1)
    flat = idx[:, 0] + m * idx[:, 1] + m * m * idx[:, 2]
    for c in (0, 13, 26):
        in_cell = flat == c
        np.testing.assert_allclose(u[0, in_cell], np.broadcast_to(v[0, in_cell].mean(axis=0), u[0, in_cell].shape),
                                   atol=1e-13)
    rel = cell_relative_velocity(r, v, L, m=m)
    t_rem = float(np.mean(kinetic_temperature(rel)))
    assert abs(t_rem - float(np.mean(kinetic_temperature(v))) * (1 - m**3 / N)) < 4 * T * np.sqrt(2 / (nb * N * 3))
    # a lone particle's relative velocity is zero; positions on the upper face stay in the box
    r1 = np.array([[0.1, 0.1, 0.1], [L, L, L - 1e-12]])
    np.testing.assert_allclose(np.asarray(cell_relative_velocity(r1, np.ones((2, 3)), L)), 0.0)


def test_vectorised_over_samples_equals_loop():
    rng = np.random.default_rng(24)
    r = rng.uniform(0, L, (4, 50, 3))
    v = rng.normal(size=(4, 50, 3))
    for method in ("fourier", "cell"):
        batch = np.asarray(relative_velocity(r, v, L, method=method))
        loop = np.stack([np.asarray(relative_velocity(r[i], v[i], L, method=method)) for i in range(4)])
        np.testing.assert_allclose(batch, loop, atol=1e-14)
    np.testing.assert_allclose(np.asarray(relative_velocity(r, v, L, method="none")), v)
    with pytest.raises(ValueError):
        relative_velocity(r, v, L, method="vortex")
    with pytest.raises(ValueError):
        fourier_flow(r, v, L, projection="exact")
    # 2-d works too
    r2 = rng.uniform(0, L, (30, 2))
    assert np.asarray(fourier_flow(r2, rng.normal(size=(30, 2)), L)).shape == (30, 2)


def test_shear_mode_energy_equipartition_and_shear():
    rng = np.random.default_rng(25)
    nb, N, T = 100, 500, 0.5
    r = rng.uniform(0, L, (nb, N, 3))
    v = rng.normal(scale=np.sqrt(T), size=(nb, N, 3))
    ratios = np.asarray(shear_mode_ratios(r, v, L, temperature=T))
    assert ratios.shape == (nb, 3)
    # each ratio ~ χ²_4/4 (two complex transverse components): std 1/√2 per value
    R = shear_mode_energy(r, v, L, temperature=T)
    assert abs(R - 1.0) < 4 * np.sqrt(0.5 / ratios.size)
    assert abs(shear_mode_energy(r, v, L) - 1.0) < 4 * np.sqrt(0.5 / ratios.size)  # own T per sample
    # literal j⊥ for k along y, one sample
    k = 2 * np.pi / L
    j = (v[0] * np.exp(-1j * k * r[0, :, 1])[:, None]).sum(axis=0)
    assert ratios[0, 1] == pytest.approx((abs(j[0]) ** 2 + abs(j[2]) ** 2) / (2 * N * T), rel=1e-10)
    # an imposed shear wave (transverse: v_x varies along y) is far above equipartition
    Rs = shear_mode_energy(r[:5], v[:5] + shear(r[:5], 1.0), L, temperature=T)
    assert Rs > 20
    # a longitudinal wave is not a shear mode
    lon = np.zeros_like(r[:20])
    lon[..., 0] = np.sin(2 * np.pi * r[:20, :, 0] / L)
    assert shear_mode_energy(r[:20], v[:20] + lon, L, temperature=T) < 1.5


def test_check_shear_modes_classifies_and_warns():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ok = check_shear_modes(1.05)
        mid = check_shear_modes(2.0)
    assert ok.label == "equipartition" and not ok.flagged
    assert mid.label == "enhanced" and not mid.flagged
    with pytest.warns(RuntimeWarning, match="12.5"):
        bad = check_shear_modes(12.5)
    assert bad.flagged and bad.label == "shear flow" and bad.ratio == 12.5
    assert SHEAR_WARN_RATIO == 3.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_shear_modes(12.5, warn=False).flagged
        assert not check_shear_modes(12.5, threshold=20).flagged
