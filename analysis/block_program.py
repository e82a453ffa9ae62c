"""The per-block analysis of a production run as one compiled program.

A production run hands its samples over in blocks of N_Δ samples (paper Sec. II:
N_Δ = 1024, Δ** apart). Everything measured on a block is a pure function of
the block's arrays, so the whole per-block analysis is traced into **one** XLA
program per (N, d, nb) shape (:func:`block_program`) instead of a dozen calls
with NumPy conversions in between; derived fields (unwrapped positions, the
velocities relative to the cell and Fourier flows, |Δq_i|²) are computed once
and shared by every estimator that uses them.

Estimators are registered in three tables, each entry one line, a function of
the :class:`BlockView` returning arrays:

* :data:`SERIES` — per-sample series (leading axis nb), e.g. T** relative to the
  local flow (Eqs. 17-18), the single-origin MSD (Eq. 11), the shear-mode ratios;
* :data:`ROWS` — one pool row per *full* block (Futrelle–McGinty estimates): the
  diagonal VACF of the raw, cell and Fourier velocities (Eq. 13), the
  multi-origin FFT MSD;
* :data:`MOMENTS` — per-block sums every block contributes to, short or full:
  the velocity moments ⟨v²⟩, ⟨v⁴⟩ (a2), and the block moments of the
  single-origin line fit (Eq. 11), so |Δq_i|² is computed once per block.

Adding an estimator, e.g. a current correlation ``currents.f(position, velocity,
box)``, is one line in one table::

    ROWS["current_transverse"] = lambda b: currents.f(b.position, b.velocity, b.box)

The numbers equal those of the separate public functions (block_vacf_components,
block_msd_fft, cell_relative_velocity, fourier_relative_velocity,
kinetic_temperature, shear_mode_ratios, msd_from_origin, velocity_moments) to
round-off: the program calls the same functions, except that the Fourier flow
(Eq. 18), the shear-mode ratios and the current correlations share one pass of
trigonometry, cos and sin of 2πx_a/L by analysis.trig.sincos_turns
(:attr:`BlockView.axis_phases`), where the public functions call ``jnp.cos``.
"""
from __future__ import annotations

import hashlib
import marshal
from functools import cached_property, lru_cache
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np

from . import _executables, currents, require_x64
from .correlation import block_vacf_components
from .currents import axis_phase_factors, block_current_correlations, block_momentum_density, unit_vector_indices
from .diffusion import block_msd_fft
from .local_flow import (
    cell_relative_velocity,
    fourier_relative_velocity,
    kinetic_temperature,
    smallest_wavevectors,
)
from .observables import velocity_moments

require_x64()

__all__ = ["BlockView", "SERIES", "ROWS", "FIELDS", "MOMENTS", "block_program", "prepare_block_program",
           "analyse_block"]


class BlockView:
    """One block's arrays inside the trace; derived fields are computed once, on first use.

    Parameters
    ----------
    time : (nb,) sample times s*.
    position : (nb, N, d) positions wrapped into [0, L)^d, in ℓ.
    unwrapped : (nb, N, d) unwrapped positions q = position + image·L, in ℓ (made by the
        caller, as SampleBlock.unwrapped, so q(0) equals the origin bit for bit).
    velocity : (nb, N, d) velocities v**.
    box : box side L in ℓ.
    origin : (N, d) unwrapped positions at the production origin (Eq. 11), in ℓ.
    cells : subcells per side of the cell method (paper: 3).
    projection : 'sum' (Eq. 18 as printed) or 'lstsq' (analysis.local_flow.fourier_flow).
    valid : None, or the number of real samples of a padded block (the first ``valid``;
        the rest repeat the last one, and every per-block sum leaves them out).
    """

    def __init__(self, time, position, unwrapped, velocity, box, origin, cells: int, projection: str,
                 valid=None):
        self.time, self.position, self.unwrapped, self.velocity = time, position, unwrapped, velocity
        self.box, self.origin, self.cells, self.projection = box, origin, cells, projection
        self.valid = valid

    def sample_mean(self, x):
        """Mean of ``x`` over the block's samples (axis 0), without a padded block's padding."""
        if self.valid is None:
            return jnp.mean(x, axis=0)
        return jnp.sum(self.real_samples(x), axis=0) / self.valid

    def real_samples(self, x):
        """``x`` with a padded block's padding samples (axis 0) set to 0 (unchanged otherwise)."""
        if self.valid is None:
            return x
        real = jnp.arange(x.shape[0]) < self.valid
        return jnp.where(real.reshape((-1,) + (1,) * (x.ndim - 1)), x, 0.0)

    @cached_property
    def v_cell(self):
        """v_i − u_cell(r_i), the cell method of Sec. III (cells^d subcells)."""
        return cell_relative_velocity(self.position, self.velocity, self.box, m=self.cells)

    @cached_property
    def axis_phases(self):
        """(cos θ_a, sin θ_a), θ_a = 2πx_a/L, each (d, nb, N): the one pass of trigonometry.

        For K₊ = (2π/L)ê_a these are cos k·r_i and sin k·r_i themselves; every wave
        vector of the current correlations is built from them by products.
        """
        return axis_phase_factors(jnp.moveaxis(self.position, -1, 0), self.box)

    @cached_property
    def momentum_density(self):
        """j(k) = Σ_i v_i e^{−ik·r_i} of the current correlations' wave vectors, (re, im) each (nb, n_k, d).

        One cache-sized loop (analysis.currents.block_momentum_density) for the current
        correlations, the Fourier flow of Eq. (18) and the shear-mode ratios.
        """
        d = self.velocity.shape[-1]
        return block_momentum_density(jnp.moveaxis(self.position, -1, 0), jnp.moveaxis(self.velocity, -1, 0),
                                      self.box, d, axis_phases=self.axis_phases)

    @cached_property
    def modes(self):
        """Momentum density of the smallest wave vectors, shared by Eq. (18) and the shear modes.

        Returns (cos k·r_i, sin k·r_i) of shape (nb, N, n_k), and Σ_i v_i cos k·r_i,
        Σ_i v_i sin k·r_i of shape (nb, n_k, d), for K₊ = (2π/L)ê_a; one pass of
        trigonometry (:attr:`axis_phases`) for analysis.local_flow.fourier_flow,
        shear_mode_ratios and the current correlations, whose momentum density
        (:attr:`momentum_density`) holds the two sums: j(ê_a) = Σ v cos − i Σ v sin.
        """
        d = self.velocity.shape[-1]
        kvec = smallest_wavevectors(d, self.box)
        c, s = (jnp.moveaxis(x, 0, -1) for x in self.axis_phases)
        unit = unit_vector_indices(d)
        re, im = self.momentum_density
        return c, s, re[:, unit, :], -im[:, unit, :], kvec

    @cached_property
    def v_fourier(self):
        """v_i − u(r_i), the Fourier flow of Eqs. (17)-(18) (as fourier_relative_velocity)."""
        if self.projection != "sum":
            return fourier_relative_velocity(self.position, self.velocity, self.box, projection=self.projection)
        c, s, sum_c, sum_s = self.modes[:4]
        n = self.velocity.shape[-2]
        re, im = (2.0 / n) * sum_c, -(2.0 / n) * sum_s  # û(k) = (2/N) Σ_i v_i e^{−ik·r_i}
        # Σ_k Re[û(k) e^{ik·r_j}] = Σ_k (re cos − im sin), the d terms written out: one fused
        # elementwise loop, where an einsum is a batch of nb (N × d)(d × d) products (1.1×
        # the whole block program at N = 108 and 500, docs/performance.md)
        u = 0.0
        for k in range(c.shape[-1]):
            u = u + (c[..., k:k + 1] * re[..., None, k, :] - s[..., k:k + 1] * im[..., None, k, :])
        return self.velocity - (u + jnp.mean(self.velocity, axis=-2, keepdims=True))

    @cached_property
    def shear_mode_ratio(self):
        """|j⊥(k)|²/((d−1)NT) per sample and k of K₊ (as analysis.local_flow.shear_mode_ratios)."""
        _, _, sum_c, sum_s, kvec = self.modes
        n, d = self.velocity.shape[-2:]
        khat = kvec / jnp.linalg.norm(kvec, axis=-1, keepdims=True)  # (n_k, d)

        def transverse(j):  # j − (j·k̂)k̂, per k
            return j - jnp.sum(j * khat, axis=-1, keepdims=True) * khat

        jt2 = jnp.sum(transverse(sum_c) ** 2 + transverse(sum_s) ** 2, axis=-1)  # |Re|² + |Im|²
        return jt2 / ((d - 1) * n * kinetic_temperature(self.velocity)[..., None])

    @cached_property
    def currents(self):
        """Current correlations C_⊥(k, lag), C_∥(k, lag) of the smallest |k| shells (analysis.currents)."""
        return block_current_correlations(self.position, self.velocity, self.box, self.velocity.shape[-1],
                                          axis_phases=self.axis_phases, momentum_density=self.momentum_density)

    @cached_property
    def square_displacement(self):
        """(nb, N) |q_i(s) − q_i(0)|² from the production origin, in ℓ² (Eq. 11)."""
        dq = self.unwrapped - self.origin
        return jnp.sum(dq * dq, axis=-1)


def _single_origin_moments(b: BlockView) -> dict:
    # Block terms of the Chan et al. pairwise update of SingleOriginMSD (line fit of Eq. 11).
    sd = b.square_displacement
    t = b.time
    dt_b = b.real_samples(t - b.sample_mean(t))
    y_mean = b.sample_mean(sd)
    return {"y_mean": y_mean, "s_ty": dt_b @ (sd - y_mean)}


def _velocity_moments(b: BlockView):
    m2, m4 = velocity_moments(b.velocity)
    return jnp.stack([b.sample_mean(m2), b.sample_mean(m4)])


#: Per-sample series: name -> f(BlockView) -> (nb, ...).
SERIES = {
    "temperature_cell": lambda b: kinetic_temperature(b.v_cell),
    "temperature_fourier": lambda b: kinetic_temperature(b.v_fourier),
    "msd_single_origin": lambda b: jnp.mean(b.square_displacement, axis=-1),
    "shear_mode_ratio": lambda b: b.shear_mode_ratio,
}

#: One pool row per full block: name -> f(BlockView) -> row.
ROWS = {
    "vacf_raw": lambda b: block_vacf_components(b.velocity),
    "vacf_cell": lambda b: block_vacf_components(b.v_cell),
    "vacf_fourier": lambda b: block_vacf_components(b.v_fourier),
    "msd": lambda b: block_msd_fft(b.unwrapped),
    # shear modes (docs/theory.md, "Beyond the paper"): one trig pass, four pool rows
    "current_transverse": lambda b: b.currents["transverse"],
    "current_longitudinal": lambda b: b.currents["longitudinal"],
    "current_transverse_directions": lambda b: b.currents["transverse_directions"],
    "current_wavenumber": lambda b: b.currents["wavenumber"],
}

#: Derived fields handed back when asked for (``fields=True``), e.g. to a streamed correlator.
FIELDS = {
    "velocity_cell": lambda b: b.v_cell,
    "velocity_fourier": lambda b: b.v_fourier,
}

#: Per-block sums of every block (short ones too): name -> f(BlockView) -> array or dict.
MOMENTS = {
    "velocity_moments": _velocity_moments,
    "single_origin": _single_origin_moments,
}


@lru_cache(maxsize=None)
def block_program(cells: int = 3, projection: str = "sum", rows: bool = True, fields: bool = False,
                  padded: bool = False):
    """Return the jit-compiled per-block analysis for one configuration (compiled once per shape).

    Parameters
    ----------
    cells : int
        Subcells per side of the cell method (paper: 3).
    projection : str
        Fourier-flow projection, 'sum' (Eq. 18) or 'lstsq'.
    rows : bool
        Also compute the :data:`ROWS` (a full block); False for a short last block.
    fields : bool
        Also return the :data:`FIELDS` (added to the moments dict).
    padded : bool
        The program takes a seventh argument, ``valid``: the block's real samples are
        its first ``valid`` (a short block padded to a fixed length, so that one
        program serves every length; :func:`analyse_block`). Needs ``rows=False``.

    Returns
    -------
    callable
        A jitted ``f(time, position, unwrapped, velocity, box, origin[, valid]) -> (series, rows, moments)``,
        three dicts of arrays keyed as :data:`SERIES`, :data:`ROWS`, :data:`MOMENTS`, whose
        compiled executables are kept on disk (analysis._executables; ``f.prepare(*args)``
        readies one without running it). The tables are read when the program is first
        traced for a shape, and their entries are part of its key.
    """
    if padded and rows:
        raise ValueError("a padded block has no pool rows (rows=False)")

    def program(time, position, unwrapped, velocity, box, origin, valid=None):
        b = BlockView(time, position, unwrapped, velocity, box, origin, cells, projection, valid)
        series = {k: f(b) for k, f in SERIES.items()}
        pool_rows = {k: f(b) for k, f in ROWS.items()} if rows else {}
        moments = {k: f(b) for k, f in MOMENTS.items()}
        if fields:
            moments.update({k: f(b) for k, f in FIELDS.items()})
        return series, pool_rows, moments

    # everything the traced program depends on besides the analysis sources (analysis._executables):
    # the configuration, the tables' entries and the currents' batch limits
    tables = tuple((k, _code_hash(f)) for table in (SERIES, ROWS, MOMENTS, FIELDS) for k, f in table.items())
    key = (cells, projection, rows, fields, padded, tables, currents.PHASE_BATCH_BYTES, currents.SAMPLE_BATCH)
    return _executables.jit(program, key=key)


def _code_hash(f) -> str:
    """Return a digest of an estimator's code (a table entry may come from outside ``analysis``), else its repr."""
    code = getattr(f, "__code__", None)
    if code is None:
        return repr(f)
    return hashlib.sha256(marshal.dumps(code)).hexdigest()[:16]


def _arguments(time, position, unwrapped, velocity, box, origin, valid=None) -> tuple:
    """Return the program's arguments as :func:`analyse_block` passes them (one signature, one program)."""
    # np.float64, not jnp.float64: the same float64 argument without a conversion program
    valid = () if valid is None else (np.int64(valid),)
    return (jnp.asarray(time, jnp.float64), jnp.asarray(position, jnp.float64), jnp.asarray(unwrapped, jnp.float64),
            jnp.asarray(velocity, jnp.float64), np.float64(box), jnp.asarray(origin, jnp.float64), *valid)


def prepare_block_program(nb: int, n: int, d: int, cells: int = 3, projection: str = "sum", rows: bool = True,
                          fields: bool = False, padded: bool = False) -> None:
    """Trace and compile :func:`block_program` for blocks of shape (nb, N, d) before the first block.

    The first :func:`analyse_block` of that shape and configuration then runs the compiled
    program at once: a run calls this in its analysis thread while the engine equilibrates,
    so that the tracing, lowering and compilation (or the read from the persistent cache,
    0.5-1 s) are off the critical path. Nothing is executed; the arguments are zeros of the
    shapes and types that :func:`analyse_block` passes (placeholders without data would be
    another signature, and the first call would compile again).

    Parameters
    ----------
    nb, n, d : int
        Samples per block, particles, dimension.
    cells, projection, rows, fields, padded : see :func:`block_program` (a padded
        program is prepared for blocks padded to nb samples).
    """
    nb, n, d = int(nb), int(n), int(d)
    f = block_program(int(cells), str(projection), bool(rows), bool(fields), padded=bool(padded))
    series = jnp.zeros((nb, n, d), jnp.float64)
    f.prepare(*_arguments(jnp.zeros(nb, jnp.float64), series, series, series, 1.0,
                          jnp.zeros((n, d), jnp.float64), nb if padded else None))


def analyse_block(time, position, unwrapped, velocity, box: float, origin, cells: int = 3,
                  projection: str = "sum", rows: bool = True, fields: bool = False,
                  pad_to: Optional[int] = None):
    """Run :func:`block_program` on one block and bring the results back as NumPy.

    Parameters
    ----------
    time : (nb,) s*; position, unwrapped, velocity : (nb, N, d) in ℓ, ℓ and v**;
    box : L in ℓ; origin : (N, d) unwrapped production-origin positions in ℓ;
    cells, projection, rows, fields : see :func:`block_program`.
    pad_to : int, optional
        A block of fewer samples (with ``rows=False``: a run's short last block) is
        padded to this many by repeating its last sample and analysed by the one
        ``padded`` program of that length, instead of a program compiled for its own
        length; the series and fields come back with nb samples, and the moments
        leave the padding out (equal to the unpadded ones to round-off).

    Returns
    -------
    (series, rows, moments) : dicts of NumPy float64 arrays (one device-to-host transfer).
    """
    nb = int(np.shape(time)[0])
    padded = pad_to is not None and not rows and nb < int(pad_to)
    f = block_program(int(cells), str(projection), bool(rows), bool(fields), padded=padded)
    valid = None
    if padded:
        extra = int(pad_to) - nb

        def pad(x):
            x = np.asarray(x, np.float64)
            return np.concatenate([x, np.repeat(x[-1:], extra, axis=0)])

        time, position, unwrapped, velocity = (pad(x) for x in (time, position, unwrapped, velocity))
        valid = nb
    out = f(*_arguments(time, position, unwrapped, velocity, box, origin, valid))
    series, pool_rows, moments = jax.device_get(out)
    if padded:  # the series and fields of the real samples only
        series = {k: v[:nb] for k, v in series.items()}
        moments = {k: (v[:nb] if k in FIELDS else v) for k, v in moments.items()}
    return series, pool_rows, moments
