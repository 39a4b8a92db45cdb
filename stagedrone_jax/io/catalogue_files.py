"""Component catalogues (motors, ESCs, propeller masses) and the scaling-law fits made from them.

Readers (each raises :class:`CatalogueFileError` naming the file, the line and the column of a
bad row):

* :func:`read_droneapp_motors` - the 204-motor SizingLab droneapp catalogue (``;``-separated);
* :func:`read_kde_cwru_motors` - the KDE Direct ``key,value`` spec tables (CWRU-VTOL);
* :func:`read_escs` - the 74-ESC droneapp catalogue;
* :func:`read_propeller_masses` - APC propeller masses vs diameter (extract, see SOURCE.md).

:func:`fit_scaling_laws` fits the laws of :mod:`stagedrone_jax.components.scaling` to the
shipped copies (``stagedrone_jax/data/catalogues/``) by least squares in log space and returns
the dictionary that ``scripts/fit_scaling.py`` writes to ``scaling_fits.json``; the tests refit
and compare, so the shipped coefficients cannot drift from the data.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import pathlib
import re

import numpy as np

from stagedrone_jax._resources import DATA_DIR
from stagedrone_jax.components.scaling import NACA4_AREA_COEFF
from stagedrone_jax.io.geometry_files import rotor_from_uiuc_file
from stagedrone_jax.io.text_files import csv_rows, read_csv_text

__all__ = [
    "CATALOGUE_DIR",
    "CatalogueFileError",
    "EscCatalogue",
    "MotorCatalogue",
    "PropellerMassCatalogue",
    "drone_motor_set",
    "fit_power_law",
    "fit_scaling_laws",
    "read_droneapp_motors",
    "read_escs",
    "read_kde_cwru_motors",
    "read_propeller_masses",
]

#: the shipped catalogue copies (SOURCE.md there cites each)
CATALOGUE_DIR = DATA_DIR / "catalogues"

#: the reference point of the motor law (Budinger et al. 2020's reference motor), kept fixed so
#: the fitted reference values compare with the published ones
TORQUE_REF_NM = 2.32
KT_REF_NMA = 0.03
#: ESC reference power (Budinger et al. 2020 / droneapp: Turnigy K-Force 70HV) and propeller
#: reference diameter (droneapp / FAST-UAV: 11 in)
ESC_POWER_REF_W = 3108.0
#: material density assumed for the APC check of the blade law (glass-filled nylon class)
BLADE_DENSITY_KG_M3 = 1400.0

MOTOR_THEORY = {
    "mass": {"torque": 3.0 / 3.5},
    "resistance": {"torque": -5.0 / 3.5, "kt": 2.0},
    "no_load_current": {"torque": 3.0 / 3.5, "kt": -1.0},
    "max_torque": {"torque": 1.0},
}


class CatalogueFileError(ValueError):
    """A component catalogue that cannot be read: names the file, the line and the column."""


@dataclasses.dataclass(frozen=True)
class MotorCatalogue:
    """Motor rows as arrays (SI units): Kt = 1 / Kv_SI, nominal and maximum torque [N m]."""

    name: tuple[str, ...]
    family: tuple[str, ...]
    kv_rpm_per_V: np.ndarray
    kt_NmA: np.ndarray
    torque_nom_Nm: np.ndarray
    torque_max_Nm: np.ndarray
    no_load_current_A: np.ndarray
    resistance_ohm: np.ndarray
    mass_kg: np.ndarray

    def __len__(self) -> int:
        return len(self.name)

    def select(self, mask) -> MotorCatalogue:
        """The rows where ``mask`` is True."""
        mask = np.asarray(mask, dtype=bool)
        idx = np.flatnonzero(mask)
        return MotorCatalogue(
            **{
                f.name: (
                    tuple(getattr(self, f.name)[i] for i in idx)
                    if isinstance(getattr(self, f.name), tuple)
                    else getattr(self, f.name)[mask]
                )
                for f in dataclasses.fields(self)
            }
        )

    @staticmethod
    def concat(*cats: MotorCatalogue) -> MotorCatalogue:
        out = {}
        for f in dataclasses.fields(MotorCatalogue):
            vals = [getattr(c, f.name) for c in cats]
            out[f.name] = sum(vals, ()) if isinstance(vals[0], tuple) else np.concatenate(vals)
        return MotorCatalogue(**out)


@dataclasses.dataclass(frozen=True)
class EscCatalogue:
    name: tuple[str, ...]
    max_current_A: np.ndarray
    mass_kg: np.ndarray
    max_voltage_V: np.ndarray
    max_power_W: np.ndarray


@dataclasses.dataclass(frozen=True)
class PropellerMassCatalogue:
    name: tuple[str, ...]
    diameter_m: np.ndarray
    mass_kg: np.ndarray


def _read_rows(path: pathlib.Path, delimiter: str, what: str):
    lines = read_csv_text(path, CatalogueFileError, what).splitlines()
    if not lines or not lines[0].strip():
        raise CatalogueFileError(f"{path}:1: empty {what} (expected a header line)")
    rows = csv_rows(lines, path, CatalogueFileError, delimiter)
    return [h.strip() for h in rows[0]], [(i + 2, r) for i, r in enumerate(rows[1:]) if any(r)]


def _number(path, line, column, text, positive=True) -> float:
    try:
        v = float(text.strip())
    except (ValueError, AttributeError):
        raise CatalogueFileError(
            f"{path}:{line}: column {column!r}: {text!r} is not a number"
        ) from None
    if not math.isfinite(v) or (positive and not v > 0):
        raise CatalogueFileError(f"{path}:{line}: column {column!r}: {v} must be finite and > 0")
    return v


def _columns(path, header, needed):
    missing = [c for c in needed if c not in header]
    if missing:
        raise CatalogueFileError(f"{path}:1: missing column(s) {missing}; header is {header}")
    return {c: header.index(c) for c in needed}


_DRONEAPP_MOTOR_COLS = {
    "kv": "Kv_rpm_v",
    "io": "Io (A)",
    "r": "r_omn",
    "m": "weight_g",
    "kt": "Kt_Nm_A",
    "tnom": "Tnom_Nm",
    "tmax": "Tmax_Nm",
}


def read_droneapp_motors(path=None) -> MotorCatalogue:
    """Read the droneapp motor catalogue (``Motors_Data.csv`` layout, ``;``-separated).

    Uses ``TYPE``, ``Model``, ``Kv_rpm_v``, ``Io (A)``, ``r_omn`` [ohm], ``weight_g``,
    ``Kt_Nm_A``, ``Tnom_Nm``, ``Tmax_Nm``; every value must be a positive number.
    """
    path = pathlib.Path(path or CATALOGUE_DIR / "motors_droneapp.csv")
    header, rows = _read_rows(path, ";", "motor catalogue")
    col = _columns(path, header, ["TYPE", "Model", *_DRONEAPP_MOTOR_COLS.values()])
    out = {k: [] for k in ("name", "family", *_DRONEAPP_MOTOR_COLS)}
    for line, r in rows:
        if len(r) < len(header):
            raise CatalogueFileError(
                f"{path}:{line}: {len(r)} fields, the header has {len(header)}"
            )
        out["name"].append(r[col["Model"]].strip())
        out["family"].append(r[col["TYPE"]].strip())
        for k, c in _DRONEAPP_MOTOR_COLS.items():
            out[k].append(_number(path, line, c, r[col[c]]))
    a = {k: np.array(v, dtype=float) for k, v in out.items() if k not in ("name", "family")}
    return MotorCatalogue(
        name=tuple(out["name"]),
        family=tuple(out["family"]),
        kv_rpm_per_V=a["kv"],
        kt_NmA=a["kt"],
        torque_nom_Nm=a["tnom"],
        torque_max_Nm=a["tmax"],
        no_load_current_A=a["io"],
        resistance_ohm=a["r"],
        mass_kg=a["m"] * 1e-3,
    )


_KDE_KEYS = {
    "kv": ("Kv (Motor Velocity Constant)", "RPM/V"),  # units are regular expressions
    "kt": ("Kt (Motor Torque Constant)", "Nm/A"),
    "icont": ("Maximum Continuous Current", "A"),  # keys are matched without a trailing *
    "io": ("Io (@10V)", "A"),
    "r": ("Rm (Wind Resistance)", "(?:\u03a9|\u2126|ohm)"),
    "m": ("Motor Weight", "g"),
}


def read_kde_cwru_motors(folder=None) -> MotorCatalogue:
    """Read the KDE Direct spec tables (``KDE-<model>-table-*.csv``, ``key,value`` rows).

    The tables give no nominal torque; it is taken as Kt x the maximum continuous current
    (180 s), the convention of the droneapp catalogue's own KDE rows (their Tnom = Tmax =
    Kt Imax), so ``torque_max_Nm`` = ``torque_nom_Nm`` here. Kt is the table's value; the mass
    is the motor without wires.
    """
    folder = pathlib.Path(folder or CATALOGUE_DIR / "kde_cwru")
    files = sorted(folder.glob("KDE-*-table-*.csv"))
    if not files:
        raise CatalogueFileError(f"{folder}: no KDE-*-table-*.csv files")
    vals = {k: [] for k in _KDE_KEYS}
    names = []
    for path in files:
        _, rows = _read_rows(path, ",", "KDE spec table")
        table = {}
        # the header line is a row too (key,value without a header)
        first = path.read_text(encoding="utf-8-sig").splitlines()[0]
        for line, r in [(1, next(csv.reader([first])))] + rows:
            if len(r) >= 2:
                table[r[0].strip().rstrip("*").strip()] = (line, r[1].strip())
        for k, (key, unit) in _KDE_KEYS.items():
            if key not in table:
                raise CatalogueFileError(f"{path}: missing row {key!r}")
            line, text = table[key]
            m = re.match(r"\s*([0-9]*\.?[0-9]+)\s*" + unit, text)
            if not m:
                raise CatalogueFileError(
                    f"{path}:{line}: {key!r}: {text!r} is not a number in {unit}"
                )
            vals[k].append(_number(path, line, key, m.group(1)))
        stem = re.match(r"KDE-(.+)-table-", path.name)
        names.append(stem.group(1).replace("_", "-") if stem else path.stem)
    a = {k: np.array(v, dtype=float) for k, v in vals.items()}
    torque = a["kt"] * a["icont"]
    return MotorCatalogue(
        name=tuple(names),
        family=("KDE-CWRU",) * len(names),
        kv_rpm_per_V=a["kv"],
        kt_NmA=a["kt"],
        torque_nom_Nm=torque,
        torque_max_Nm=torque.copy(),
        no_load_current_A=a["io"],
        resistance_ohm=a["r"],
        mass_kg=a["m"] * 1e-3,
    )


def read_escs(path=None) -> EscCatalogue:
    """Read the droneapp ESC catalogue (``Model;Imax.in[A];m[g];Vmax.in[V];Pmax.in[W]``)."""
    path = pathlib.Path(path or CATALOGUE_DIR / "esc_droneapp.csv")
    header, rows = _read_rows(path, ";", "ESC catalogue")
    cols = ["Model", "Imax.in[A]", "m[g]", "Vmax.in[V]", "Pmax.in[W]"]
    col = _columns(path, header, cols)
    out = {c: [] for c in cols}
    for line, r in rows:
        if len(r) < len(header):
            raise CatalogueFileError(
                f"{path}:{line}: {len(r)} fields, the header has {len(header)}"
            )
        out["Model"].append(r[col["Model"]].strip())
        for c in cols[1:]:
            out[c].append(_number(path, line, c, r[col[c]]))
    return EscCatalogue(
        name=tuple(out["Model"]),
        max_current_A=np.array(out["Imax.in[A]"]),
        mass_kg=np.array(out["m[g]"]) * 1e-3,
        max_voltage_V=np.array(out["Vmax.in[V]"]),
        max_power_W=np.array(out["Pmax.in[W]"]),
    )


def read_propeller_masses(path=None) -> PropellerMassCatalogue:
    """Read the APC propeller mass extract.

    Columns ``model,family,diameter_in,pitch_in,mass_oz,mass_g`` (see SOURCE.md)."""
    path = pathlib.Path(path or CATALOGUE_DIR / "apc_propeller_mass.csv")
    header, rows = _read_rows(path, ",", "propeller mass table")
    col = _columns(path, header, ["model", "diameter_in", "mass_g"])
    names, d, m = [], [], []
    for line, r in rows:
        if len(r) < len(header):
            raise CatalogueFileError(
                f"{path}:{line}: {len(r)} fields, the header has {len(header)}"
            )
        names.append(r[col["model"]].strip())
        d.append(_number(path, line, "diameter_in", r[col["diameter_in"]]) * 0.0254)
        m.append(_number(path, line, "mass_g", r[col["mass_g"]]) * 1e-3)
    return PropellerMassCatalogue(name=tuple(names), diameter_m=np.array(d), mass_kg=np.array(m))


# ----------------------------------------------------------------------------------------- fits


def fit_power_law(y, factors: dict, fixed: dict | None = None) -> dict:
    """Least squares of ln y = ln y_ref + sum_k a_k ln x_k (x_k already divided by its reference).

    Args:
        y: (n,) positive values.
        factors: name -> (n,) positive normalised regressors x_k.
        fixed: name -> exponent held fixed (the theory value); the others are fitted.
    Returns ``{"ref", "exponents", "log_std", "max_abs_log", "median_log", "n"}``: the fitted
    y_ref, all exponents, and the residual ln(y / law) statistics (std with n - p dof).
    """
    fixed = dict(fixed or {})
    ly = np.log(np.asarray(y, float))
    offset = np.zeros_like(ly)
    free = []
    for k, x in factors.items():
        if k in fixed:
            offset += fixed[k] * np.log(x)
        else:
            free.append(k)
    A = np.column_stack([np.ones_like(ly)] + [np.log(factors[k]) for k in free])
    coef, *_ = np.linalg.lstsq(A, ly - offset, rcond=None)
    res = ly - offset - A @ coef
    dof = max(len(ly) - A.shape[1], 1)
    exps = {**fixed, **{k: float(c) for k, c in zip(free, coef[1:], strict=True)}}
    return {
        "ref": float(np.exp(coef[0])),
        "exponents": {k: exps[k] for k in factors},
        "log_std": float(np.sqrt(np.sum(res**2) / dof)),
        "max_abs_log": float(np.max(np.abs(res))),
        "median_log": float(np.median(res)),
        "n": int(len(ly)),
    }


#: catalogue families that are multirotor outrunners (the fit set); maxon EC are industrial
#: inrunners rated for continuous duty, reported apart
DRONE_FAMILIES = ("AXI", "SCORPION", "KDEDirect", "KDE-CWRU")


def drone_motor_set(droneapp: MotorCatalogue, kde: MotorCatalogue) -> MotorCatalogue:
    """The fit set: the droneapp outrunners plus the KDE tables of motors not already in it."""
    have = set(droneapp.name)
    extra = kde.select([n not in have for n in kde.name])
    both = MotorCatalogue.concat(droneapp, extra)
    return both.select([f in DRONE_FAMILIES for f in both.family])


def _motor_fits(cat: MotorCatalogue, fixed: bool) -> dict:
    t = cat.torque_nom_Nm / TORQUE_REF_NM
    k = cat.kt_NmA / KT_REF_NMA
    th = MOTOR_THEORY

    def fx(name):
        return th[name] if fixed else {}

    return {
        "mass": fit_power_law(cat.mass_kg, {"torque": t}, fx("mass")),
        "resistance": fit_power_law(cat.resistance_ohm, {"torque": t, "kt": k}, fx("resistance")),
        "no_load_current": fit_power_law(
            cat.no_load_current_A, {"torque": t, "kt": k}, fx("no_load_current")
        ),
    }


def _span(x) -> list[float]:
    return [float(np.min(x)), float(np.max(x))]


def fit_scaling_laws(catalogue_dir=None) -> dict:
    """Fit every law to the shipped catalogues; the content of ``scaling_fits.json``.

    Motors: the drone outrunner set (:func:`drone_motor_set`) at the theory exponents (the
    reference values the laws use) and with free exponents (the check); maximum torque on the
    AXI and Scorpion rows only (the KDE rows list one continuous rating as both); maxon EC
    reported apart. ESC: mass vs rated power. Blade: the solid-section law on the APC 4.2x4
    planform vs APC propeller masses (effective thickness ratio at an assumed density).
    """
    d = pathlib.Path(catalogue_dir or CATALOGUE_DIR)
    droneapp = read_droneapp_motors(d / "motors_droneapp.csv")
    kde = read_kde_cwru_motors(d / "kde_cwru")
    drone = drone_motor_set(droneapp, kde)
    theory = _motor_fits(drone, fixed=True)
    free = _motor_fits(drone, fixed=False)
    peak = drone.select([f in ("AXI", "SCORPION") for f in drone.family])
    tmax_fixed = fit_power_law(
        peak.torque_max_Nm, {"torque": peak.torque_nom_Nm / TORQUE_REF_NM}, {"torque": 1.0}
    )
    tmax_free = fit_power_law(peak.torque_max_Nm, {"torque": peak.torque_nom_Nm / TORQUE_REF_NM})
    theory["max_torque"], free["max_torque"] = tmax_fixed, tmax_free
    maxon = droneapp.select([f.startswith("maxon") for f in droneapp.family])
    per_family = {}
    for fam in DRONE_FAMILIES:
        sub = drone.select([f == fam for f in drone.family])
        if len(sub):
            per_family[fam] = {
                "n": len(sub),
                "median_log_mass": float(
                    np.median(
                        np.log(sub.mass_kg)
                        - np.log(theory["mass"]["ref"])
                        - (3 / 3.5) * np.log(sub.torque_nom_Nm / TORQUE_REF_NM)
                    )
                ),
            }
    motor = {
        "fit_set": "droneapp AXI + Scorpion + KDE rows and the KDE CWRU tables not in droneapp",
        "n": len(drone),
        "reference": {
            "torque_ref_Nm": TORQUE_REF_NM,
            "kt_ref_NmA": KT_REF_NMA,
            "mass_ref_kg": theory["mass"]["ref"],
            "resistance_ref_ohm": theory["resistance"]["ref"],
            "no_load_current_ref_A": theory["no_load_current"]["ref"],
            "max_torque_ref_Nm": theory["max_torque"]["ref"],
        },
        "theory_exponents": theory,
        "free_exponents": free,
        "per_family": per_family,
        "maxon_ec_free_exponents": _motor_fits(maxon, fixed=False),
        "validity": {"torque_Nm": _span(drone.torque_nom_Nm), "kt_NmA": _span(drone.kt_NmA)},
    }

    esc = read_escs(d / "esc_droneapp.csv")
    p = esc.max_power_W / ESC_POWER_REF_W
    esc_fixed = fit_power_law(esc.mass_kg, {"power": p}, {"power": 1.0})
    esc_free = fit_power_law(esc.mass_kg, {"power": p})
    esc_out = {
        "n": len(esc.name),
        "reference": {"power_ref_W": ESC_POWER_REF_W, "mass_ref_kg": esc_fixed["ref"]},
        "theory_exponents": esc_fixed,
        "free_exponents": esc_free,
        "validity": {"power_W": _span(esc.max_power_W)},
    }

    props = read_propeller_masses(d / "apc_propeller_mass.csv")
    rotor = rotor_from_uiuc_file(d / "apcff_4.2x4_geom.txt", radius_m=1.0, n_blades=2)
    # the solid law per unit (density * thickness ratio) at R = 1: m = 2 k I2 R^3 rho t/c
    i2 = float(np.sum(np.asarray(rotor.weight_R) * np.asarray(rotor.chord_R) ** 2))
    unit = 2.0 * NACA4_AREA_COEFF * i2 * (props.diameter_m / 2.0) ** 3  # x rho t/c
    eff = fit_power_law(props.mass_kg / unit, {"d": props.diameter_m / 0.2794}, {"d": 0.0})
    free_d = fit_power_law(props.mass_kg, {"d": props.diameter_m / 0.2794})
    blade = {
        "n": len(props.name),
        "planform": "UIUC APC 4.2x4 (c/R vs r/R), root cut-out 0.15, 2 blades, solid NACA 4-digit",
        "chord_sq_integral": i2,
        "reference": {
            "density_kg_m3": BLADE_DENSITY_KG_M3,
            "thickness_ratio": eff["ref"] / BLADE_DENSITY_KG_M3,
        },
        "density_x_thickness_ratio": eff,
        "free_diameter_exponent": free_d,
        "validity": {"radius_m": _span(props.diameter_m / 2.0)},
    }
    return {
        "generated_by": "scripts/fit_scaling.py (catalogue_files.fit_scaling_laws)",
        "log": "natural log; log_std = std of ln(data / law), max_abs_log = max |ln(data / law)|",
        "motor": motor,
        "esc": esc_out,
        "blade": blade,
    }
