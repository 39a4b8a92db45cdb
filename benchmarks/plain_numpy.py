"""The plain baseline: the staged-battery sweep as a user would write it with NumPy and loops.

This is the comparison point of ``benchmarks/run.py`` (issue 5): no JAX, no batching, no power
curve. For every stage count I and every stage i it solves the hover BEMT for the stage thrust
directly (RPM by a bracketed root in log RPM, each BEMT pass a Python loop over blade stations,
each station's inflow angle by its own scalar bracketed root), exactly the way the paper describes
the cost ("prediction cost grows with the number of stages").

Same equations and the same inputs as the package (read from a config through our NumPy-side
loaders; only arrays are taken from them, none of our JAX functions run):

- rotor: linear twist/taper on Gauss-Legendre stations (``rotor.parametric_rotor``);
- element: ``g(phi) = 4 F r sin|sin| - sigma_r/2 (cl cos - cd sin)`` with the Prandtl tip factor
  (``bemt._element``; no swirl, no hub loss - the paper cases' options), polar by the same
  Catmull-Rom bicubic over (alpha, log10 Re) (``polar.lookup``);
- root finding: the same fixed-count Illinois steps and brackets (``rootfind.illinois``), 24 per
  element and 10 for RPM (``BemtOptions.n_iter``, ``hover_at_thrust(n_iter_rpm=10)``), so the
  scalar BEMT agrees with ours to rounding (tests/test_benchmark_baseline.py);
- recursion: paper eqs 1-4 (``staging.run_stages``): T = W g / M, P = P_shaft / eta, C = 1000 P t
  M / V, m = a C^2 + b C + c, W -= m.

Scope: constant motor efficiency (the paper cases), tip loss on, no swirl; anything else raises.

Two variants: :func:`hover_scalar` (a scalar loop over stations, the plain way) and
:func:`hover_vector` (NumPy-vectorised over the stations: a stronger, still-plain baseline).

    python benchmarks/plain_numpy.py configs/paper_7kg.toml --max-stages 5
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np

G0 = 9.80665  # standard gravity [m/s^2] (same constant as stagedrone_jax.system.staging.G0)
_EPS_ANGLE = 1e-6  # inner end of the inflow bracket [rad] (bemt._EPS_ANGLE)
_HI_ANGLE = math.pi / 2 - 1e-3  # outer end of the inflow bracket [rad]
_EPS64 = 10 * np.finfo(np.float64).eps


@dataclasses.dataclass(frozen=True)
class PlainCase:
    """Every input of one case as plain floats and NumPy arrays (SI units)."""

    takeoff_mass_kg: float
    battery_budget_kg: float
    n_rotors: float
    stall_ct_over_sigma: float
    radius_m: float
    n_blades: float
    r_R: np.ndarray  # station radii r/R
    weight_R: np.ndarray  # quadrature weights in r/R
    chord_R: np.ndarray
    theta_rad: np.ndarray
    cl: np.ndarray  # (n_re, n_alpha) polar tables
    cd: np.ndarray
    log10_re_min: float
    dlog10_re: float
    density_kg_m3: float
    viscosity_Pa_s: float
    motor_efficiency: float  # constant eta = P_shaft / P_elec
    pack_a_kg_per_mAh2: float
    pack_b_kg_per_mAh: float
    pack_c_kg: float
    pack_voltage_V: float
    root_cutout: float = 0.15
    n_iter: int = 24
    n_iter_rpm: int = 10

    @property
    def dry_mass_kg(self) -> float:
        return self.takeoff_mass_kg - self.battery_budget_kg

    @property
    def solidity(self) -> float:
        """Geometric solidity N_b c_mean / (pi R) (as Rotor.solidity)."""
        span = 1.0 - self.root_cutout
        return self.n_blades * float(np.sum(self.weight_R * self.chord_R)) / (math.pi * span)


def case_from_config(path) -> tuple[PlainCase, float]:
    """(PlainCase, target endurance [h]) from a TOML config, via our NumPy-side loaders."""
    from stagedrone_jax.components.pack import paper_pack_model
    from stagedrone_jax.io.config import load_config
    from stagedrone_jax.io.polar_files import load_polar

    cfg = load_config(path)
    r, m, b, v = cfg.rotor, cfg.motor, cfg.battery, cfg.vehicle
    if r.geometry_file or r.swirl or r.hub_loss or not r.tip_loss:
        raise ValueError("plain baseline: parametric rotor with tip loss, no swirl/hub loss only")
    if m.model != "constant" or b.model != "paper":
        raise ValueError("plain baseline: constant motor efficiency and the paper pack model only")
    polar = load_polar(r.airfoil)
    cl = np.asarray(polar.cl, np.float64)
    cd = np.asarray(polar.cd, np.float64) + (r.cd_offset or 0.0)
    pack = paper_pack_model(b.cells)
    # rotor geometry: linear twist and taper on Gauss-Legendre stations (rotor.parametric_rotor)
    x, w = np.polynomial.legendre.leggauss(r.n_stations)
    r0 = r.root_cutout
    span = 1.0 - r0
    rr = r0 + span * (x + 1.0) / 2.0
    pitch = r.pitch_075_deg
    if pitch is None:
        pitch = r.root_pitch_deg - r.twist_deg * (0.75 - r0) / span
    theta_deg = pitch - r.twist_deg * (rr - 0.75) / span
    c_mean = r.solidity * math.pi / r.n_blades
    c_root = 2.0 * c_mean / (1.0 + r.taper_ratio)
    chord = c_root * (1.0 + (r.taper_ratio - 1.0) * (rr - r0) / span)
    a = cfg.atmosphere
    case = PlainCase(
        takeoff_mass_kg=v.takeoff_mass_kg,
        battery_budget_kg=v.battery_budget,
        n_rotors=float(v.n_rotors),
        stall_ct_over_sigma=0.2,
        radius_m=r.radius_m,
        n_blades=float(r.n_blades),
        r_R=rr,
        weight_R=span * w / 2.0,
        chord_R=chord,
        theta_rad=np.deg2rad(theta_deg),
        cl=cl,
        cd=cd,
        log10_re_min=float(polar.log10_re_min),
        dlog10_re=float(polar.dlog10_re),
        density_kg_m3=a.density_kg_m3,
        viscosity_Pa_s=a.viscosity_Pa_s,
        motor_efficiency=min(m.efficiency * m.efficiency_scale, 1.0),
        pack_a_kg_per_mAh2=float(pack.a_kg_per_mAh2),
        pack_b_kg_per_mAh=float(pack.b_kg_per_mAh),
        pack_c_kg=float(pack.c_kg),
        pack_voltage_V=b.cells * b.cell_voltage_V,
        root_cutout=r0,
    )
    return case, cfg.mission.target_endurance_min / 60.0


# ---------------------------------------------------------------------------------------------
# scalar pieces
# ---------------------------------------------------------------------------------------------


def illinois(f, lo, hi, n_iter):
    """Fixed-count Illinois (modified regula falsi) on [lo, hi]: (x, bracketed)."""
    flo, fhi = f(lo), f(hi)
    bracketed = flo * fhi <= 0.0
    a, b, fa, fb, side = lo, hi, flo, fhi, 0
    for _ in range(n_iter):
        denom = fb - fa
        c = (a * fb - b * fa) / denom if denom != 0.0 else 0.5 * (a + b)
        c = min(max(c, min(a, b)), max(a, b))
        fc = f(c)
        if fc * fb > 0.0:
            if side == -1:
                fa = 0.5 * fa
            side = -1
        else:
            a, fa, side = b, fb, 1
        b, fb = c, fc
        if fc == 0.0:
            a, fa = c, fc
    x = b if abs(fb) <= abs(fa) else a
    if not bracketed:
        x = lo if abs(flo) <= abs(fhi) else hi
    return x, bracketed


def _cr_weights(t):
    t2 = t * t
    t3 = t2 * t
    return (
        0.5 * (-t3 + 2.0 * t2 - t),
        0.5 * (3.0 * t3 - 5.0 * t2 + 2.0),
        0.5 * (-3.0 * t3 + 4.0 * t2 + t),
        0.5 * (t3 - t2),
    )


def polar_lookup(case: PlainCase, alpha, re):
    """(cl, cd) by the Catmull-Rom bicubic over (alpha periodic, log10 Re clamped); scalars."""
    n_r, n_a = case.cl.shape
    u = (alpha + math.pi) * (n_a / (2.0 * math.pi))
    i0 = math.floor(u)
    wa = _cr_weights(u - i0)
    ia = [(i0 + k) % n_a for k in (-1, 0, 1, 2)]
    if n_r == 1:
        rows_l, rows_d, wr, jr = case.cl, case.cd, (1.0,), (0,)
    else:
        v = (math.log10(max(re, 1.0)) - case.log10_re_min) / case.dlog10_re
        v = min(max(v, 0.0), n_r - 1.0)
        j0 = min(max(math.floor(v), 0), n_r - 2)
        wr = _cr_weights(v - j0)
        jr = [min(max(j0 + k, 0), n_r - 1) for k in (-1, 0, 1, 2)]
        rows_l, rows_d = case.cl, case.cd
    cl = cd = 0.0
    for wi, j in zip(wr, jr, strict=True):
        row_l, row_d = rows_l[j], rows_d[j]
        sl = sd = 0.0
        for wj, i in zip(wa, ia, strict=True):
            sl += wj * row_l[i]
            sd += wj * row_d[i]
        cl += wi * sl
        cd += wi * sd
    return float(cl), float(cd)


def _element_scalar(case: PlainCase, theta, r, chord_R, re_scale):
    """(dC_T, dC_Q, phi) of one blade element (no swirl; tip loss)."""
    sigma_r = case.n_blades * chord_R / math.pi
    nb = case.n_blades

    def aero(phi):
        s = math.sin(phi)
        c = math.cos(phi)
        f = 0.5 * nb * (1.0 - r) / (r * max(abs(s), 1e-9))
        e = min(max(math.exp(-f), 0.0), 1.0 - _EPS64)
        F = max((2.0 / math.pi) * math.acos(e), 1e-6)
        cl, cd = polar_lookup(case, theta - phi, re_scale * r / max(c, 1e-6))
        return F, s, c, cl * c - cd * s, cl * s + cd * c

    def residual(phi):
        F, s, _, cn, _ = aero(phi)
        return 4.0 * F * r * s * abs(s) - 0.5 * sigma_r * cn

    positive = residual(_EPS_ANGLE) < 0.0
    lo, hi = (_EPS_ANGLE, _HI_ANGLE) if positive else (-_HI_ANGLE, _EPS_ANGLE)
    phi, _ = illinois(residual, lo, hi, case.n_iter)
    _, _, c, cn, ct = aero(phi)
    U2 = (r / max(c, 1e-6)) ** 2
    return 0.5 * sigma_r * U2 * cn, 0.5 * sigma_r * U2 * ct * r


def hover_scalar(case: PlainCase, rpm):
    """(thrust [N], shaft power [W], C_T) at ``rpm``: a Python loop over stations."""
    omega = rpm * (2.0 * math.pi / 60.0)
    R = case.radius_m
    rho = case.density_kg_m3
    C_T = C_P = 0.0
    for k in range(case.r_R.size):
        re_scale = rho * omega * R * (case.chord_R[k] * R) / case.viscosity_Pa_s
        dct, dcq = _element_scalar(
            case, float(case.theta_rad[k]), float(case.r_R[k]), float(case.chord_R[k]), re_scale
        )
        C_T += case.weight_R[k] * dct
        C_P += case.weight_R[k] * dcq
    q = rho * math.pi * R**2 * (omega * R) ** 2
    return C_T * q, C_P * q * R * omega, C_T


# ---------------------------------------------------------------------------------------------
# NumPy-vectorised over stations (a stronger plain baseline)
# ---------------------------------------------------------------------------------------------


def _lookup_vec(case: PlainCase, alpha, re):
    n_r, n_a = case.cl.shape
    u = (alpha + np.pi) * (n_a / (2.0 * np.pi))
    i0 = np.floor(u)
    wa = np.stack(_cr_weights(u - i0), -1)  # (n, 4)
    ia = np.mod(i0.astype(np.int64)[:, None] + np.arange(-1, 3), n_a)
    if n_r == 1:
        return np.sum(case.cl[0][ia] * wa, -1), np.sum(case.cd[0][ia] * wa, -1)
    v = (np.log10(np.maximum(re, 1.0)) - case.log10_re_min) / case.dlog10_re
    v = np.clip(v, 0.0, n_r - 1.0)
    j0 = np.clip(np.floor(v), 0, n_r - 2)
    wr = np.stack(_cr_weights(v - j0), -1)
    jr = np.clip(j0.astype(np.int64)[:, None] + np.arange(-1, 3), 0, n_r - 1)
    w = wr[:, :, None] * wa[:, None, :]  # (n, 4, 4)
    cl = np.sum(case.cl[jr[:, :, None], ia[:, None, :]] * w, (-1, -2))
    cd = np.sum(case.cd[jr[:, :, None], ia[:, None, :]] * w, (-1, -2))
    return cl, cd


def _illinois_vec(f, lo, hi, n_iter):
    flo, fhi = f(lo), f(hi)
    a, b, fa, fb = lo.copy(), hi.copy(), flo, fhi
    side = np.zeros(lo.shape, np.int64)
    for _ in range(n_iter):
        denom = fb - fa
        safe = denom != 0.0
        c = np.where(safe, (a * fb - b * fa) / np.where(safe, denom, 1.0), 0.5 * (a + b))
        c = np.clip(c, np.minimum(a, b), np.maximum(a, b))
        fc = f(c)
        same = fc * fb > 0.0
        a_new = np.where(same, a, b)
        fa_new = np.where(same, np.where(side == -1, 0.5 * fa, fa), fb)
        side = np.where(same, -1, 1)
        done = fc == 0.0
        a, fa = np.where(done, c, a_new), np.where(done, fc, fa_new)
        b, fb = c, fc
    x = np.where(np.abs(fb) <= np.abs(fa), b, a)
    return np.where(flo * fhi <= 0.0, x, np.where(np.abs(flo) <= np.abs(fhi), lo, hi))


def hover_vector(case: PlainCase, rpm):
    """(thrust [N], shaft power [W], C_T) at ``rpm``: NumPy arrays over the stations."""
    omega = rpm * (2.0 * np.pi / 60.0)
    R = case.radius_m
    rho = case.density_kg_m3
    r, theta = case.r_R, case.theta_rad
    sigma_r = case.n_blades * case.chord_R / np.pi
    re_scale = rho * omega * R * (case.chord_R * R) / case.viscosity_Pa_s

    def aero(phi):
        s, c = np.sin(phi), np.cos(phi)
        f = 0.5 * case.n_blades * (1.0 - r) / (r * np.maximum(np.abs(s), 1e-9))
        e = np.clip(np.exp(-f), 0.0, 1.0 - _EPS64)
        F = np.maximum((2.0 / np.pi) * np.arccos(e), 1e-6)
        cl, cd = _lookup_vec(case, theta - phi, re_scale * r / np.maximum(c, 1e-6))
        return F, s, c, cl * c - cd * s, cl * s + cd * c

    def residual(phi):
        F, s, _, cn, _ = aero(phi)
        return 4.0 * F * r * s * np.abs(s) - 0.5 * sigma_r * cn

    positive = residual(np.full(r.shape, _EPS_ANGLE)) < 0.0
    lo = np.where(positive, _EPS_ANGLE, -_HI_ANGLE)
    hi = np.where(positive, _HI_ANGLE, _EPS_ANGLE)
    phi = _illinois_vec(residual, lo, hi, case.n_iter)
    _, _, c, cn, ct = aero(phi)
    U2 = (r / np.maximum(c, 1e-6)) ** 2
    C_T = float(np.sum(case.weight_R * 0.5 * sigma_r * U2 * cn))
    C_P = float(np.sum(case.weight_R * 0.5 * sigma_r * U2 * ct * r))
    q = rho * np.pi * R**2 * (omega * R) ** 2
    return C_T * q, C_P * q * R * omega, C_T


# ---------------------------------------------------------------------------------------------
# RPM for a thrust, and the staging recursion
# ---------------------------------------------------------------------------------------------


def hover_at_thrust(case: PlainCase, thrust_N, hover=hover_scalar):
    """(shaft power [W], rpm) for ``thrust_N``: log-RPM bracket +-0.7 around the C_T estimate at
    a 150 m/s tip speed, 10 Illinois steps (as bemt.hover_at_thrust)."""
    R = case.radius_m
    rpm_guess = 150.0 / R * 60.0 / (2.0 * math.pi)
    ct_ref = hover(case, rpm_guess)[2]
    ct_ref = ct_ref if ct_ref > 0 else 1.0
    t = max(thrust_N, 1e-12)
    omega_est = math.sqrt(t / (case.density_kg_m3 * math.pi * R**4 * ct_ref))
    x_est = math.log(omega_est * 60.0 / (2.0 * math.pi))
    x, _ = illinois(
        lambda x: hover(case, math.exp(x))[0] / t - 1.0, x_est - 0.7, x_est + 0.7, case.n_iter_rpm
    )
    rpm = math.exp(x)
    return hover(case, rpm)[1], rpm


def run_stages(case: PlainCase, durations_h, shaft_power=None, hover=hover_scalar):
    """One allocation (list of stage durations [h]): (total pack mass [kg], feasible, details).

    ``shaft_power(thrust_N) -> (P_shaft [W], rpm)``; default: the direct BEMT RPM solve."""
    if shaft_power is None:

        def shaft_power(t):
            return hover_at_thrust(case, t, hover)

    n, volts = case.n_rotors, case.pack_voltage_V
    weight, total, feasible = case.takeoff_mass_kg, 0.0, True
    rows = []
    for t_h in durations_h:  # one BEMT RPM solve per stage
        thrust = weight * G0 / n
        p_shaft, rpm = shaft_power(thrust)
        p_elec = p_shaft / case.motor_efficiency
        capacity = 1000.0 * p_elec * t_h * n / volts
        pack = (case.pack_a_kg_per_mAh2 * capacity + case.pack_b_kg_per_mAh) * capacity
        pack += case.pack_c_kg
        v_tip = rpm * (2.0 * math.pi / 60.0) * case.radius_m
        q = case.density_kg_m3 * math.pi * case.radius_m**2 * v_tip**2
        ct_sigma = thrust / (q * case.solidity)
        if ct_sigma > case.stall_ct_over_sigma or weight < case.dry_mass_kg - 1e-9:
            feasible = False
        rows.append((weight, thrust, p_shaft, rpm, capacity, pack))
        total += pack
        weight -= pack
    if total > case.battery_budget_kg * (1.0 + 1e-9):
        feasible = False
    return total, feasible, rows


def sweep_target(case: PlainCase, endurance_h, stage_counts, shaft_power=None, hover=hover_scalar):
    """Target mode: total pack mass [kg] and feasibility for each I in ``stage_counts``."""
    totals, feasible = [], []
    for n_stages in stage_counts:  # Python loop over stage counts ...
        total, ok, _ = run_stages(
            case, [endurance_h / n_stages] * n_stages, shaft_power, hover
        )  # ... and over stages inside
        totals.append(total)
        feasible.append(ok)
    return np.array(totals), np.array(feasible)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config")
    ap.add_argument("--max-stages", type=int, default=5)
    ap.add_argument("--vector", action="store_true", help="NumPy-vectorised stations")
    args = ap.parse_args()
    case, target_h = case_from_config(args.config)
    t0 = time.perf_counter()
    counts = range(1, args.max_stages + 1)
    totals, ok = sweep_target(
        case, target_h, counts, hover=hover_vector if args.vector else hover_scalar
    )
    dt = time.perf_counter() - t0
    for n, m, f in zip(counts, totals, ok, strict=True):
        print(f"{n:4d} {m:9.4f} kg {'feasible' if f else 'infeasible'}")
    print(f"{dt:.2f} s for I = 1..{args.max_stages}")


if __name__ == "__main__":
    main()
