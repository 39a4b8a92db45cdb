"""Rotor geometry as one PyTree, built from parameters or from tabulated (e.g. measured UIUC)
stations.

The builders return a :class:`Rotor` whose stations are Gauss-Legendre nodes on
[root cut-out, tip]: no node sits at the hub or the tip, where the Prandtl factor vanishes and
element solves are ill-posed (a trap CCBlade.jl users report), and the radial integral converges
spectrally for smooth loadings.

Conventions (the paper quotes "linear twist" as a positive number and gives either a pitch or a
root pitch; we keep both readings explicit):
- ``twist_deg``: total linear twist from the root cut-out to the tip, positive = washout (pitch
  falls towards the tip), as in Kim & Son (2025) section 3 ("a linear twist angle of 25 deg").
- ``pitch_075_deg``: geometric pitch at r = 0.75 R. ``root_pitch_deg``: pitch at the root
  cut-out (the verification case quotes "a root pitch angle of 10 deg"). The two are related by
  theta_root = theta_75 + twist (0.75 - r0) / (1 - r0).
- ``solidity``: geometric solidity sigma = N_b c_mean / (pi R), with c_mean the mean chord over the
  blade span (r0..R); for a constant chord this is the usual N_b c / (pi R).
- ``taper_ratio``: tip chord / root chord (linear taper); 1 = constant chord.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jax import Array

from stagedrone_jax.numerics.checks import check_fields


class Rotor(eqx.Module):
    """A rotor at its radial stations (all lengths relative to the radius unless named ``_m``).

    Attributes:
        radius_m: tip radius R [m].
        n_blades: blade count (float array so designs with different counts can be vmapped).
        r_R: (n,) station radii r/R.
        weight_R: (n,) quadrature weights in r/R (sum = 1 - root cut-out).
        chord_R: (n,) chord c/R.
        theta_rad: (n,) geometric pitch at each station [rad].
        root_cutout: r0/R.
    """

    radius_m: Array
    n_blades: Array
    r_R: Array
    weight_R: Array
    chord_R: Array
    theta_rad: Array
    root_cutout: Array

    def __check_init__(self):
        """Values known at construction must describe a rotor (traced values are not checked
        here; :func:`stagedrone_jax.aero.bemt.hover` checks the radius at run time)."""
        rules = (
            ("radius_m", lambda v: np.isfinite(v) & (v > 0), "must be finite and > 0 m"),
            (
                "n_blades",
                lambda v: np.isfinite(v) & (v >= 1) & (v == np.round(v)),
                "must be a whole number >= 1",
            ),
            ("chord_R", lambda v: np.isfinite(v) & (v > 0), "chord c/R must be finite and > 0"),
            ("r_R", lambda v: np.isfinite(v) & (v >= 0) & (v <= 1), "must be finite, in [0, 1]"),
            ("weight_R", np.isfinite, "must be finite"),
            ("theta_rad", np.isfinite, "blade pitch must be finite"),
            (
                "root_cutout",
                lambda v: np.isfinite(v) & (v >= 0) & (v < 1),
                "must be finite, in [0, 1)",
            ),
        )
        check_fields(self, "Rotor", rules)

    @property
    def n_stations(self) -> int:
        return self.r_R.shape[-1]

    @property
    def solidity(self) -> Array:
        """Geometric solidity N_b c_mean / (pi R) (c_mean over the blade span)."""
        span = 1.0 - self.root_cutout
        return self.n_blades * jnp.sum(self.weight_R * self.chord_R, -1) / (jnp.pi * span)

    @property
    def disk_area_m2(self) -> Array:
        return jnp.pi * self.radius_m**2

    def pitch_at_deg(self, r_R: float) -> Array:
        """Geometric pitch [deg] interpolated at r/R (linear between stations)."""
        return jnp.rad2deg(jnp.interp(r_R, self.r_R, self.theta_rad))

    def with_collective(self, delta_deg) -> Rotor:
        """The same rotor with the whole blade pitched by ``delta_deg``."""
        return eqx.tree_at(lambda r: r.theta_rad, self, self.theta_rad + jnp.deg2rad(delta_deg))


def gauss_legendre_stations(root_cutout, n_stations: int):
    """(r/R, weights) of an n-point Gauss-Legendre rule on [root_cutout, 1]."""
    x, w = np.polynomial.legendre.leggauss(n_stations)
    span = 1.0 - root_cutout
    r = root_cutout + span * (jnp.asarray(x) + 1.0) / 2.0
    return r, span * jnp.asarray(w) / 2.0


def parametric_rotor(
    radius_m,
    solidity,
    twist_deg,
    pitch_075_deg=None,
    *,
    root_pitch_deg=None,
    n_blades=2,
    root_cutout=0.15,
    taper_ratio=1.0,
    n_stations: int = 24,
) -> Rotor:
    """Rotor with linear taper and linear twist (pure JAX: differentiable in every argument
    except ``n_stations``). Give exactly one of ``pitch_075_deg`` and ``root_pitch_deg``."""
    if (pitch_075_deg is None) == (root_pitch_deg is None):
        raise ValueError("give exactly one of pitch_075_deg and root_pitch_deg")
    r0 = jnp.asarray(root_cutout, dtype=jnp.result_type(float))
    r, w = gauss_legendre_stations(r0, n_stations)
    nb = jnp.asarray(n_blades, dtype=r.dtype)
    span = 1.0 - r0
    if pitch_075_deg is None:
        pitch_075_deg = root_pitch_deg - twist_deg * (0.75 - r0) / span
    theta_deg = pitch_075_deg - twist_deg * (r - 0.75) / span
    c_mean = solidity * jnp.pi / nb
    c_root = 2.0 * c_mean / (1.0 + taper_ratio)
    chord = c_root * (1.0 + (taper_ratio - 1.0) * (r - r0) / span)
    return Rotor(
        radius_m=jnp.asarray(radius_m, r.dtype),
        n_blades=nb,
        r_R=r,
        weight_R=w,
        chord_R=chord,
        theta_rad=jnp.deg2rad(theta_deg),
        root_cutout=r0,
    )


def tabulated_rotor(
    r_R, chord_R, beta_deg, *, radius_m, n_blades=2, n_stations: int = 24, root_cutout=None
) -> Rotor:
    """Rotor from tabulated stations (e.g. a UIUC geometry file), resampled linearly onto
    Gauss-Legendre nodes between the first tabulated station (or ``root_cutout``) and the tip."""
    r_R = np.asarray(r_R, float)
    r0 = float(r_R[0] if root_cutout is None else root_cutout)
    r, w = gauss_legendre_stations(r0, n_stations)
    r_np = np.asarray(r)
    # extend the table to the tip if it stops short, holding the last values
    chord = np.interp(r_np, r_R, np.asarray(chord_R, float))
    beta = np.interp(r_np, r_R, np.asarray(beta_deg, float))
    return Rotor(
        radius_m=jnp.asarray(radius_m, float),
        n_blades=jnp.asarray(n_blades, float),
        r_R=r,
        weight_R=w,
        chord_R=jnp.asarray(chord),
        theta_rad=jnp.deg2rad(jnp.asarray(beta)),
        root_cutout=jnp.asarray(r0),
    )
