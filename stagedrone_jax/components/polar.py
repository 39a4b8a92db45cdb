"""Airfoil polars as smooth, differentiable (alpha, Re) tables.

A :class:`Polar` holds lift and drag coefficients on a *uniform* grid: angle of attack over the
full circle [-pi, pi) (periodic) and log10(Re) over a closed range. Lookups use a tensor-product
Catmull-Rom cubic (C1-continuous, so gradients have no kinks at the knots) and need no search,
which keeps the BEMT inner loop cheap. Re outside the table is clamped to its nearest edge (the
gradient with respect to Re is then zero; documented in docs/design.md); the BEMT reports it as
the RE_BELOW_TABLE / RE_ABOVE_TABLE notice (:func:`stagedrone_jax.aero.bemt.table_range_status`).

Readers for XFOIL/xflr5 and CCBlade-style files, and post-stall (Viterna) extension, live in
:mod:`stagedrone_jax.io.polar_files`; they all end in :meth:`Polar.from_samples`.

A blade whose section changes along the span is a :class:`SectionedPolar`: several tables at
given r/R, blended linearly in r/R between neighbouring sections. Both are
:class:`AbstractPolar` s: the BEMT asks ``polar.at_station(alpha, re, r_R)`` for the
coefficients and ``polar.range_flags(...)`` for the table-range notices, and never dispatches on
the type.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from stagedrone_jax.numerics.checks import check_fields, concrete

#: (field, rule, what is allowed) for the values of a drag-polar table that are known at
#: construction (traced values are not checked): cl finite, cd finite and >= 0 (a negative drag
#: would give a rotor more than ideal efficiency), a finite Re grid with positive spacing
_TABLE_RULES = (
    ("cl", np.isfinite, "must be finite"),
    ("cd", lambda v: np.isfinite(v) & (v >= 0), "drag must be finite and >= 0"),
    ("log10_re_min", np.isfinite, "must be finite"),
    ("dlog10_re", lambda v: np.isfinite(v) & (v > 0), "must be finite and > 0"),
)


class AbstractPolar(eqx.Module):
    """Section coefficients along a blade: (cl, cd) at an angle of attack, a Reynolds number and
    a station r/R. :class:`Polar` (one section for the whole blade) and :class:`SectionedPolar`
    (sections at given r/R) are the final models; both hold ``cl`` and ``cd`` tables whose last
    two axes are (Re, alpha)."""

    cl: eqx.AbstractVar[Array]
    cd: eqx.AbstractVar[Array]

    @property
    def n_alpha(self) -> int:
        return self.cl.shape[-1]

    @property
    def n_re(self) -> int:
        return self.cl.shape[-2]

    @abc.abstractmethod
    def at_station(self, alpha_rad, re, r_R) -> tuple[Array, Array]:
        """(cl, cd) at angle of attack ``alpha_rad`` [rad], Reynolds number ``re`` and blade
        station ``r_R`` (elementwise; the arguments broadcast)."""

    @abc.abstractmethod
    def range_flags(self, alpha_rad, re, r_R) -> tuple[Array, Array, Array]:
        """(Re below the table, Re above the table, alpha outside the data) as booleans, per
        element of the broadcast arguments: what the BEMT's RE_BELOW_TABLE / RE_ABOVE_TABLE /
        ALPHA_OUTSIDE_DATA notices report. A single-Re (Re-independent) table sets neither Re
        flag. No gradient."""

    @abc.abstractmethod
    def with_cd_offset(self, delta_cd: float) -> AbstractPolar:
        """The same polar with ``delta_cd`` added to every drag coefficient."""

    @property
    @abc.abstractmethod
    def re_range(self) -> tuple[float, float]:
        """(lowest, highest) tabulated Reynolds number (over all sections)."""

    @abc.abstractmethod
    def polar_at(self, r_R: float) -> Polar:
        """The section at blade station ``r_R`` as one :class:`Polar` table (for reports that
        read a table, e.g. its maximum lift; eager, not for traced code)."""


class Polar(AbstractPolar):
    """Lift/drag table over a uniform, periodic alpha grid and a uniform log10(Re) grid.

    Attributes:
        cl: (n_re, n_alpha) lift coefficient.
        cd: (n_re, n_alpha) drag coefficient.
        log10_re_min: lowest tabulated log10(Re).
        dlog10_re: log10(Re) spacing (> 0; 1.0 when n_re == 1).
        alpha_data_lo_rad, alpha_data_hi_rad: the angles of attack the source data cover (the
            rest of the circle is an extension, e.g. Viterna); -pi..pi (all data) unless a
            reader extended partial data. Only read for the ALPHA_OUTSIDE_DATA notice
            (:func:`stagedrone_jax.aero.bemt.table_range_status`), never by the lookup.
    The alpha grid is alpha_k = -pi + k * 2 pi / n_alpha, k = 0..n_alpha-1.
    """

    cl: Array
    cd: Array
    log10_re_min: Array
    dlog10_re: Array
    alpha_data_lo_rad: Array = eqx.field(default=-np.pi)
    alpha_data_hi_rad: Array = eqx.field(default=np.pi)

    def __check_init__(self):
        """Values known at construction must be a drag polar: cl finite, cd finite and >= 0 (a
        negative drag would give a rotor more than ideal efficiency), a finite Re grid with
        positive spacing (traced values are not checked here)."""
        check_fields(self, "Polar", _TABLE_RULES)
        cl, cd = concrete(self.cl), concrete(self.cd)
        if cl is not None and cd is not None and (cl.ndim < 2 or cl.shape != cd.shape):
            raise ValueError(
                f"Polar: cl and cd must be (n_re, n_alpha) tables of one shape, got {cl.shape} "
                f"and {cd.shape}"
            )

    @property
    def re_range(self) -> tuple[float, float]:
        lo = float(self.log10_re_min)
        hi = lo + float(self.dlog10_re) * (self.n_re - 1)
        return 10.0**lo, 10.0**hi

    @staticmethod
    def from_samples(
        alpha_deg,
        re,
        cl,
        cd,
        *,
        n_alpha: int = 720,
        n_re: int | None = None,
        alpha_data_deg: tuple[float, float] | None = None,
    ) -> Polar:
        """Build a polar from full-circle samples at one or more Reynolds numbers.

        Args:
            alpha_deg: (n,) angles of attack [deg] covering -180..180 (sorted, any spacing), or a
                list of such arrays, one per Re.
            re: (m,) Reynolds numbers, ascending.
            cl, cd: (m, n) coefficients (or lists of arrays matching ``alpha_deg``).
            n_alpha: points of the uniform periodic alpha grid (720 -> 0.5 deg).
            n_re: points of the uniform log10(Re) grid (default: max(m, 2*m-1) when m > 1).
            alpha_data_deg: (lo, hi) [deg], the range the measured/computed data cover before
                an extension to the full circle (default: all of it).
        Resampling is linear (NumPy, at load time); the runtime lookup is cubic.
        """
        re = np.atleast_1d(np.asarray(re, dtype=float))
        m = re.size
        if isinstance(alpha_deg, (list, tuple)) and np.ndim(alpha_deg[0]) == 1:
            alphas = [np.asarray(a, float) for a in alpha_deg]
        else:
            alphas = [np.asarray(alpha_deg, float)] * m
        cls = [np.asarray(c, float) for c in (cl if m > 1 or np.ndim(cl) == 2 else [cl])]
        cds = [np.asarray(c, float) for c in (cd if m > 1 or np.ndim(cd) == 2 else [cd])]
        if not (len(alphas) == len(cls) == len(cds) == m):
            raise ValueError("alpha_deg, cl and cd must have one row per Reynolds number")
        if np.any(np.diff(re) <= 0) or np.any(re <= 0):
            raise ValueError("Reynolds numbers must be positive and strictly ascending")
        grid_deg = -180.0 + np.arange(n_alpha) * 360.0 / n_alpha
        cl_rows, cd_rows = [], []
        for a, c_l, c_d in zip(alphas, cls, cds, strict=True):
            if a[0] > -179.0 or a[-1] < 179.0:
                raise ValueError(
                    "polar samples must span -180..180 deg; extend them first "
                    "(stagedrone_jax.io.polar_files.viterna_extend)"
                )
            cl_rows.append(np.interp(grid_deg, a, c_l, period=360.0))
            cd_rows.append(np.interp(grid_deg, a, c_d, period=360.0))
        cl_t, cd_t = np.array(cl_rows), np.array(cd_rows)
        log_re = np.log10(re)
        if m == 1:
            lo, dlog = log_re[0], 1.0
        else:
            n_re = n_re or max(m, 2 * m - 1)
            grid_re = np.linspace(log_re[0], log_re[-1], n_re)
            cl_t = np.array([np.interp(grid_re, log_re, cl_t[:, k]) for k in range(n_alpha)]).T
            cd_t = np.array([np.interp(grid_re, log_re, cd_t[:, k]) for k in range(n_alpha)]).T
            lo, dlog = grid_re[0], grid_re[1] - grid_re[0]
        data_range = {}
        if alpha_data_deg is not None:
            a_lo, a_hi = (float(v) for v in alpha_data_deg)
            if not (-180.0 <= a_lo < a_hi <= 180.0):
                raise ValueError(f"alpha_data_deg = {alpha_data_deg}: need -180 <= lo < hi <= 180")
            data_range = dict(
                alpha_data_lo_rad=jnp.asarray(np.deg2rad(a_lo)),
                alpha_data_hi_rad=jnp.asarray(np.deg2rad(a_hi)),
            )
        return Polar(
            cl=jnp.asarray(cl_t),
            cd=jnp.asarray(cd_t),
            log10_re_min=jnp.asarray(lo),
            dlog10_re=jnp.asarray(dlog),
            **data_range,
        )

    @staticmethod
    def thin_airfoil(
        cl_alpha_per_rad: float = 2 * np.pi,
        cd0: float = 0.0,
        alpha0_deg: float = 0.0,
        *,
        n_alpha: int = 720,
    ) -> Polar:
        """Analytic check polar: cl = cl_alpha sin(a - a0) cos(a - a0)... linear near zero.

        Uses cl = (cl_alpha / 2) sin(2 (alpha - alpha0)), which is periodic, equals the linear
        lift slope for small angles, and keeps the closed-form tests well posed. cd = cd0.
        Independent of Re.
        """
        a = np.deg2rad(-180.0 + np.arange(n_alpha) * 360.0 / n_alpha)
        cl = 0.5 * cl_alpha_per_rad * np.sin(2.0 * (a - np.deg2rad(alpha0_deg)))
        cd = np.full_like(a, cd0)
        return Polar(
            cl=jnp.asarray(cl[None, :]),
            cd=jnp.asarray(cd[None, :]),
            log10_re_min=jnp.asarray(5.0),
            dlog10_re=jnp.asarray(1.0),
        )

    def with_cd_offset(self, delta_cd: float) -> Polar:
        """The same polar with ``delta_cd`` added to every drag coefficient (e.g. +0.014 for a
        low-Re test, as CCBlade.jl's authors do for the Ramasamy rotor)."""
        return eqx.tree_at(lambda p: p.cd, self, self.cd + delta_cd)

    def __call__(self, alpha_rad, re) -> tuple[Array, Array]:
        """(cl, cd) at angle of attack ``alpha_rad`` [rad] and Reynolds number ``re``."""
        return lookup(self, alpha_rad, re)

    def polar_at(self, r_R: float) -> Polar:
        """This polar, whatever the station."""
        del r_R
        return self

    def at_station(self, alpha_rad, re, r_R) -> tuple[Array, Array]:
        """One section for the whole blade: :func:`lookup`, whatever the station."""
        del r_R
        return lookup(self, alpha_rad, re)

    def range_flags(self, alpha_rad, re, r_R) -> tuple[Array, Array, Array]:
        del r_R
        alpha_rad = jax.lax.stop_gradient(jnp.asarray(alpha_rad))
        if self.n_re > 1:
            log_re = jnp.log10(jnp.maximum(jax.lax.stop_gradient(jnp.asarray(re)), 1.0))
            lo = self.log10_re_min
            hi = lo + self.dlog10_re * (self.n_re - 1)
            slack = 1e-9 * self.dlog10_re
            below, above = log_re < lo - slack, log_re > hi + slack
        else:
            below = above = jnp.zeros(jnp.shape(alpha_rad), bool)
        wrapped = jnp.mod(alpha_rad + jnp.pi, 2.0 * jnp.pi) - jnp.pi
        outside = (wrapped < self.alpha_data_lo_rad) | (wrapped > self.alpha_data_hi_rad)
        return below, above, outside


def _catmull_rom_weights(t):
    t2 = t * t
    t3 = t2 * t
    return (
        0.5 * (-t3 + 2.0 * t2 - t),
        0.5 * (3.0 * t3 - 5.0 * t2 + 2.0),
        0.5 * (-3.0 * t3 + 4.0 * t2 + t),
        0.5 * (t3 - t2),
    )


def lookup(polar: Polar, alpha_rad, re) -> tuple[Array, Array]:
    """Smooth (C1) bicubic lookup of (cl, cd); alpha wraps periodically, Re is clamped.

    Elementwise over any shape of ``alpha_rad`` / ``re``: cl and cd are read together as one
    complex table cl + i cd, each of the 4 x 4 knots of the patch around a point is one scalar
    gather from it, and the Catmull-Rom weighted sum is written out in plain multiply-adds.
    Every array in it then has the shape of the query, so XLA fuses the whole lookup into one
    loop. (The earlier form gathered a (2, 4, 4) real patch per point and contracted it with
    ``einsum``: 185 ns per vmapped lookup on one core against 28 ns for 32 real scalar gathers,
    and fewer still with 16 complex ones; benchmarks/NOTES.md section 8. The forms agree to
    rounding, tests/test_kernels.py.)
    """
    n_a = polar.n_alpha
    n_r = polar.n_re
    dtype = jnp.result_type(alpha_rad, polar.cl.dtype)
    alpha_rad = jnp.asarray(alpha_rad, dtype)
    u = (alpha_rad + jnp.pi) * (n_a / (2.0 * jnp.pi))
    i0 = jnp.floor(u)
    wa = _catmull_rom_weights(u - i0)
    i0 = i0.astype(jnp.int32)
    ia = [jnp.mod(i0 + k, n_a) for k in _OFFSETS.tolist()]  # periodic in alpha
    if n_r == 1:
        rows = [ia]
        wr = (1.0,)
    else:
        log_re = jnp.log10(jnp.maximum(jnp.asarray(re, dtype), 1.0))
        v = (log_re - polar.log10_re_min) / polar.dlog10_re
        v = jnp.clip(v, 0.0, n_r - 1.0)
        j0 = jnp.clip(jnp.floor(v), 0, n_r - 2)
        wr = _catmull_rom_weights(v - j0)
        j0 = j0.astype(jnp.int32)
        offs = [jnp.clip(j0 + k, 0, n_r - 1) * n_a for k in _OFFSETS.tolist()]  # Re clamped
        rows = [[o + a for a in ia] for o in offs]
    flat = jax.lax.complex(polar.cl, polar.cd).reshape(-1)
    acc = 0.0
    for w_row, row in zip(wr, rows, strict=True):
        knots = [flat.at[k].get(mode="promise_in_bounds") for k in row]
        acc = acc + w_row * (
            wa[0] * knots[0] + wa[1] * knots[1] + wa[2] * knots[2] + wa[3] * knots[3]
        )
    return jnp.real(acc), jnp.imag(acc)


_OFFSETS = np.array([-1, 0, 1, 2], dtype=np.int32)


class SectionedPolar(AbstractPolar):
    """Several airfoil sections along the span, each with its own (alpha, Re) table, blended
    linearly in r/R between neighbouring sections.

    Blending rule: a station at r/R between sections k and k+1 (at s_k < s_{k+1}) gets
    ``c = (1 - t) c_k(alpha, Re) + t c_{k+1}(alpha, Re)``, ``t = (r/R - s_k) / (s_{k+1} - s_k)``,
    for cl and cd alike; a station inboard of the first section uses the first, one outboard of
    the last uses the last (t clamped to [0, 1]); a station exactly at s_k uses section k alone.
    Codes that take airfoils along the span either give each station its own section (CCBlade:
    one airfoil per section, Ning 2014; AeroDyn v15: an airfoil ID per blade node, ``BlAFID``,
    OpenFAST documentation), which this rule gives for stations placed on the sections, or
    interpolate the section performance linearly in radius between the two neighbouring
    profiles (OpenFOAM ``rotorDiskSource``, ``bladeModel::interpolate``: indices i1, i2 and an
    interpolation factor "for interpolating profile performance", cpp.openfoam.org). The linear
    blend is chosen because it keeps the loads continuous in r/R, hence in the root cut-out and
    the station positions that design variables move, where a nearest-section choice steps.

    Each section keeps its own uniform log10(Re) grid (``log10_re_min[k]``, ``dlog10_re[k]``,
    ``n_re_rows[k]`` rows) so its lookup is its own :class:`Polar`'s and its Re range, and the
    RE_BELOW_TABLE / RE_ABOVE_TABLE notices, stay its own; the tables are stacked on one shape
    (n_sections, n_re, n_alpha), a section with fewer Re rows padded with copies of its last
    row that its lookup never reads. The alpha grid is the common periodic one. Build it with
    :meth:`from_polars`.

    Attributes:
        r_R: (S,) section positions r/R, strictly increasing in [0, 1].
        cl, cd: (S, n_re, n_alpha) tables.
        log10_re_min, dlog10_re: (S,) each section's Re grid.
        n_re_rows: (S,) int32, each section's own number of Re rows (<= n_re); 1 for a
            single-Re (Re-independent) section, which sets no Re notice (as a one-row
            :class:`Polar`).
        alpha_data_lo_rad, alpha_data_hi_rad: (S,) the alpha range each section's data cover.
    """

    r_R: Array
    cl: Array
    cd: Array
    log10_re_min: Array
    dlog10_re: Array
    n_re_rows: Array
    alpha_data_lo_rad: Array
    alpha_data_hi_rad: Array

    def __check_init__(self):
        """Known values must be sections of drag polars: r/R finite, in [0, 1] and strictly
        increasing; cl finite, cd finite and >= 0; tables (S, n_re, n_alpha) of one shape."""
        position = (
            "r_R",
            lambda v: np.isfinite(v) & (v >= 0) & (v <= 1),
            "must be finite, in [0, 1]",
        )
        check_fields(self, "SectionedPolar", (position, *_TABLE_RULES))
        r = concrete(self.r_R)
        if r is not None and (r.ndim != 1 or np.any(np.diff(r) <= 0)):
            raise ValueError(f"SectionedPolar: r_R = {r}: must be strictly increasing")
        cl, cd = concrete(self.cl), concrete(self.cd)
        if cl is not None and cd is not None and (cl.ndim != 3 or cl.shape != cd.shape):
            raise ValueError(
                "SectionedPolar: cl and cd must be (n_sections, n_re, n_alpha) tables of one "
                f"shape, got {cl.shape} and {cd.shape}"
            )
        if cl is not None and r is not None and r.shape[-1] != cl.shape[-3]:
            raise ValueError(
                f"SectionedPolar: {r.shape[-1]} section positions for {cl.shape[-3]} tables"
            )
        rows = concrete(self.n_re_rows)
        if rows is not None and cl is not None and np.any((rows < 1) | (rows > cl.shape[-2])):
            raise ValueError(
                f"SectionedPolar: n_re_rows = {rows}: each must be in [1, {cl.shape[-2]}]"
            )

    @property
    def n_sections(self) -> int:
        return self.cl.shape[-3]

    @property
    def re_range(self) -> tuple[float, float]:
        lo = np.asarray(self.log10_re_min, float)
        rows = np.asarray(self.n_re_rows)
        hi = lo + np.asarray(self.dlog10_re, float) * (rows - 1)
        dep = rows > 1
        if not dep.any():  # every section Re-independent: as a one-row Polar
            return 10.0 ** float(lo[0]), 10.0 ** float(lo[0])
        return 10.0 ** float(lo[dep].min()), 10.0 ** float(hi[dep].max())

    @staticmethod
    def from_polars(r_R, polars) -> SectionedPolar:
        """Sections ``polars`` (each a :class:`Polar`) at ``r_R`` (strictly increasing in
        [0, 1]).

        The tables are stacked on one shape, n_re the most Re rows of any section (the others
        padded with copies of their last row, outside their own grid, so each section's
        lookup is unchanged) and n_alpha the finest alpha grid: a section on a coarser one is
        resampled at load time by its own smooth lookup at the common grid's knots (the only
        resampling; the polars the package reads all use 720 points)."""
        polars = list(polars)
        r = np.asarray(r_R, float)
        if r.ndim != 1 or r.size != len(polars) or r.size < 1:
            raise ValueError("SectionedPolar.from_polars: one r/R per polar, at least one")
        n_a = max(p.n_alpha for p in polars)
        n_r = max(p.n_re for p in polars)
        cls, cds = [], []
        for p in polars:
            cl, cd = np.asarray(p.cl, float), np.asarray(p.cd, float)
            if p.n_alpha != n_a:
                grid_a = -np.pi + np.arange(n_a) * 2.0 * np.pi / n_a
                knots = float(p.log10_re_min) + float(p.dlog10_re) * np.arange(p.n_re)
                aa, rr = np.meshgrid(grid_a, 10.0**knots)
                c_l, c_d = lookup(p, jnp.asarray(aa), jnp.asarray(rr))
                cl, cd = np.asarray(c_l, float), np.maximum(np.asarray(c_d, float), 0.0)
            pad = n_r - p.n_re
            cls.append(np.concatenate([cl, np.repeat(cl[-1:], pad, axis=0)]))
            cds.append(np.concatenate([cd, np.repeat(cd[-1:], pad, axis=0)]))
        dtype = jnp.result_type(float)

        def stacked(name):
            return jnp.asarray([float(getattr(p, name)) for p in polars], dtype)

        return SectionedPolar(
            r_R=jnp.asarray(r, dtype),
            cl=jnp.asarray(np.stack(cls), dtype),
            cd=jnp.asarray(np.stack(cds), dtype),
            log10_re_min=stacked("log10_re_min"),
            dlog10_re=stacked("dlog10_re"),
            n_re_rows=jnp.asarray([p.n_re for p in polars], jnp.int32),
            alpha_data_lo_rad=stacked("alpha_data_lo_rad"),
            alpha_data_hi_rad=stacked("alpha_data_hi_rad"),
        )

    def section(self, k: int) -> Polar:
        """Section ``k`` as a :class:`Polar` (its own rows of the stacked table)."""
        rows = int(self.n_re_rows[k])
        return Polar(
            cl=self.cl[k, :rows],
            cd=self.cd[k, :rows],
            log10_re_min=self.log10_re_min[k],
            dlog10_re=self.dlog10_re[k],
            alpha_data_lo_rad=self.alpha_data_lo_rad[k],
            alpha_data_hi_rad=self.alpha_data_hi_rad[k],
        )

    def polar_at(self, r_R: float) -> Polar:
        """The blend at station ``r_R`` as one :class:`Polar` on the inboard section's grid:
        its table is (1 - t) section k + t section k+1 evaluated at that grid's knots (exact
        there; section k+1 by its own smooth lookup), its data's alpha range the intersection
        of the two where both carry weight."""
        k, t = (float(v) for v in self.blend(jnp.asarray(r_R, self.r_R.dtype)))
        k = int(k)
        own = self.section(k)
        if t == 0.0:
            return own
        other = self.section(k + 1)
        if t == 1.0:
            return other
        grid_a = -np.pi + np.arange(own.n_alpha) * 2.0 * np.pi / own.n_alpha
        knots = float(own.log10_re_min) + float(own.dlog10_re) * np.arange(own.n_re)
        aa, rr = np.meshgrid(grid_a, 10.0**knots)
        cl1, cd1 = lookup(other, jnp.asarray(aa), jnp.asarray(rr))
        return Polar(
            cl=(1.0 - t) * own.cl + t * cl1,
            cd=jnp.maximum((1.0 - t) * own.cd + t * cd1, 0.0),
            log10_re_min=own.log10_re_min,
            dlog10_re=own.dlog10_re,
            alpha_data_lo_rad=jnp.maximum(own.alpha_data_lo_rad, other.alpha_data_lo_rad),
            alpha_data_hi_rad=jnp.minimum(own.alpha_data_hi_rad, other.alpha_data_hi_rad),
        )

    def blend(self, r_R) -> tuple[Array, Array]:
        """(k, t): the inboard section index (int32, 0..S-2) and the weight t in [0, 1] of
        section k+1 at station ``r_R`` (elementwise); the station's coefficients are
        (1 - t) section k + t section k+1 (see the class docstring)."""
        s = self.r_R
        r = jnp.asarray(r_R, s.dtype)
        n = self.n_sections
        if n == 1:
            return jnp.zeros(jnp.shape(r), jnp.int32), jnp.zeros_like(r)
        # number of interior section positions at or inboard of r: 0..S-2
        k = jnp.sum(r[..., None] >= s[1:-1], axis=-1).astype(jnp.int32)
        s_k, s_k1 = s[k], s[k + 1]
        t = jnp.clip((r - s_k) / (s_k1 - s_k), 0.0, 1.0)
        return k, t

    def weights(self, r_R) -> Array:
        """(..., S) blend weight of every section at station ``r_R`` (two non-zero at most,
        summing to 1)."""
        k, t = self.blend(r_R)
        n = self.n_sections
        onehot = jax.nn.one_hot(k, n, dtype=t.dtype)
        nxt = jax.nn.one_hot(jnp.minimum(k + 1, n - 1), n, dtype=t.dtype)
        return (1.0 - t)[..., None] * onehot + t[..., None] * nxt

    def at_station(self, alpha_rad, re, r_R) -> tuple[Array, Array]:
        alpha_rad, re, r_R = jnp.broadcast_arrays(
            jnp.asarray(alpha_rad), jnp.asarray(re), jnp.asarray(r_R)
        )
        k, t = self.blend(r_R)
        cl0, cd0 = _section_lookup(self, k, alpha_rad, re)
        if self.n_sections == 1:
            return cl0, cd0
        cl1, cd1 = _section_lookup(self, k + 1, alpha_rad, re)
        return cl0 + t * (cl1 - cl0), cd0 + t * (cd1 - cd0)

    def range_flags(self, alpha_rad, re, r_R) -> tuple[Array, Array, Array]:
        """Per element, over the (at most two) sections with a non-zero blend weight at the
        station: Re outside that section's range (Re-dependent sections only), alpha outside
        that section's data."""
        alpha_rad, re, r_R = jnp.broadcast_arrays(
            jax.lax.stop_gradient(jnp.asarray(alpha_rad)),
            jax.lax.stop_gradient(jnp.asarray(re)),
            jax.lax.stop_gradient(jnp.asarray(r_R)),
        )
        k, t = self.blend(r_R)
        log_re = jnp.log10(jnp.maximum(re, 1.0))
        wrapped = jnp.mod(alpha_rad + jnp.pi, 2.0 * jnp.pi) - jnp.pi
        below = above = outside = jnp.zeros(jnp.shape(alpha_rad), bool)
        n = self.n_sections
        for idx, used in ((k, t < 1.0), (jnp.minimum(k + 1, n - 1), t > 0.0)):
            lo = self.log10_re_min[idx]
            step = self.dlog10_re[idx]
            rows = self.n_re_rows[idx]
            hi = lo + step * (rows - 1)
            dep = (rows > 1) & used
            slack = 1e-9 * step
            below = below | (dep & (log_re < lo - slack))
            above = above | (dep & (log_re > hi + slack))
            out = (wrapped < self.alpha_data_lo_rad[idx]) | (wrapped > self.alpha_data_hi_rad[idx])
            outside = outside | (used & out)
        return below, above, outside

    def with_cd_offset(self, delta_cd: float) -> SectionedPolar:
        """Every section with ``delta_cd`` added to its drag coefficients."""
        return eqx.tree_at(lambda p: p.cd, self, self.cd + delta_cd)


def _section_lookup(polar: SectionedPolar, k, alpha_rad, re) -> tuple[Array, Array]:
    """:func:`lookup` in section ``k`` (int array, elementwise) of a :class:`SectionedPolar`:
    the same Catmull-Rom sum, with the section's Re grid (its own rows only) and its table's
    offset gathered per element."""
    n_a = polar.n_alpha
    n_r = polar.n_re
    dtype = jnp.result_type(alpha_rad, polar.cl.dtype)
    alpha_rad = jnp.asarray(alpha_rad, dtype)
    base = k * (n_r * n_a)
    u = (alpha_rad + jnp.pi) * (n_a / (2.0 * jnp.pi))
    i0 = jnp.floor(u)
    wa = _catmull_rom_weights(u - i0)
    i0 = i0.astype(jnp.int32)
    ia = [jnp.mod(i0 + j, n_a) for j in _OFFSETS.tolist()]
    if n_r == 1:
        rows = [[base + a for a in ia]]
        wr = (1.0,)
    else:
        log_re = jnp.log10(jnp.maximum(jnp.asarray(re, dtype), 1.0))
        top = polar.n_re_rows[k] - 1  # the section's own last row (0 for a single-Re one)
        v = (log_re - polar.log10_re_min[k]) / polar.dlog10_re[k]
        v = jnp.clip(v, 0.0, top.astype(dtype))
        j0 = jnp.clip(jnp.floor(v), 0, jnp.maximum(top - 1, 0).astype(dtype))
        wr = _catmull_rom_weights(v - j0)
        j0 = j0.astype(jnp.int32)
        offs = [base + jnp.clip(j0 + j, 0, top) * n_a for j in _OFFSETS.tolist()]
        rows = [[o + a for a in ia] for o in offs]
    flat = jax.lax.complex(polar.cl, polar.cd).reshape(-1)
    acc = 0.0
    for w_row, row in zip(wr, rows, strict=True):
        knots = [flat.at[i].get(mode="promise_in_bounds") for i in row]
        acc = acc + w_row * (
            wa[0] * knots[0] + wa[1] * knots[1] + wa[2] * knots[2] + wa[3] * knots[3]
        )
    return jnp.real(acc), jnp.imag(acc)
