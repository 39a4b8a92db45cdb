"""Generate the packaged NeuralFoil polars: naca0012_neuralfoil.csv (the paper's section, the
default of default_polar()) and clarky_neuralfoil.csv (the default section of a new config).

Both are analysed with NeuralFoil (P. Sharpe and R. J. Hansman, "NeuralFoil: An Airfoil
Aerodynamics Analysis Tool Using Physics-Informed Machine Learning", arXiv:2503.16323, 2025;
github.com/peterdsharpe/NeuralFoil, MIT licence), model "xlarge", free transition, Mach 0, alpha
-20..20 deg in 0.5 deg steps. NeuralFoil's standalone output beyond about +-20..25 deg is not
physical (its analysis_confidence falls to ~0 and cd drops back to ~0.01 near 90 deg), so each
table is extended beyond +-20 deg with Viterna-Corrigan (stagedrone_jax.io.polar_files.
viterna_extend, cd_max = 1.29, i.e. aspect ratio 10, as in the Ramasamy/CCBlade NACA 0012 table).

``--airfoil naca0012`` (default): analytic NACA 4-digit thickness, open trailing edge,
cosine-spaced; n_crit 9; 12 log-spaced Re from 2e4 to 3e6; cl and cd symmetrised.

``--airfoil clarky``: the UIUC Airfoil Coordinates Database Clark Y (``clarky.dat``, 121 points,
Selig order; M. S. Selig, UIUC Applied Aerodynamics Group), copied unchanged to
stagedrone_jax/data/polars/clarky_uiuc_coordinates.dat; n_crit 7 (as the packaged XFOIL Clark Y
table ``clarky_xfoil`` it is checked against, and qprop.c's APC validation); 15 log-spaced Re
from 2e4 to 2e6 (small to large multirotor props); no symmetrisation (cambered).

``--coordinates FILE --n-crit N --out PATH``: any section, from a Selig-ordered coordinate file
(one title line, then ``x y`` rows, unit chord), at the transition criterion ``N`` (default 7);
``--re-min``, ``--re-max`` and ``--n-re`` set the log-spaced Re grid (default 1e4..1e6, 15).
docs/lowre_transition.md chooses n_crit for propellers from four static tests. The result is a
project-format CSV that ``rotor.airfoil = "PATH"`` (or ``load_polar(PATH)``) reads.

Usage (needs NeuralFoil, e.g. the optional ``polargen`` extra ``pip install -e .[polargen]``, or
a separate venv with neuralfoil, numpy, jax and equinox and ``PYTHONPATH=.``)::

    python scripts/make_default_polar.py [--airfoil naca0012|clarky] [--out PATH]
    python scripts/make_default_polar.py --coordinates FILE --n-crit N --out PATH

The output is deterministic (NeuralFoil is a fixed NumPy network).
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
from collections.abc import Callable

import numpy as np

from stagedrone_jax.io.polar_files import DATA_DIR, viterna_extend

RE_GRID = np.geomspace(2.0e4, 3.0e6, 12)  # the NACA 0012 table's
ALPHA_NF_DEG = np.arange(-20.0, 20.0 + 1e-9, 0.5)  # NeuralFoil range; Viterna beyond
N_CRIT = 9.0  # the NACA 0012 table's
MODEL_SIZE = "xlarge"
CD_MAX = 1.29  # = 1.11 + 0.018 * 10 (Viterna-Corrigan, aspect ratio 10)
COMMAND = "python scripts/make_default_polar.py"
CLARKY_COORDINATES = DATA_DIR / "clarky_uiuc_coordinates.dat"


def naca4_symmetric_coordinates(thickness: float = 0.12, n_per_side: int = 161) -> np.ndarray:
    """Selig-ordered (upper TE -> LE -> lower TE) coordinates of a symmetric NACA 4-digit
    section, unit chord, cosine spacing, standard open trailing edge (coefficient -0.1015)."""
    beta = np.linspace(0.0, np.pi, n_per_side)
    x = 0.5 * (1.0 - np.cos(beta))
    yt = (
        5.0
        * thickness
        * (0.2969 * np.sqrt(x) - 0.1260 * x - 0.3516 * x**2 + 0.2843 * x**3 - 0.1015 * x**4)
    )
    upper = np.stack([x[::-1], yt[::-1]], axis=1)
    lower = np.stack([x[1:], -yt[1:]], axis=1)
    return np.concatenate([upper, lower])


def clarky_coordinates() -> np.ndarray:
    """The packaged UIUC Clark Y coordinates (Selig order, unit chord, one title line)."""
    xy = np.loadtxt(CLARKY_COORDINATES, skiprows=1)
    if xy.shape != (121, 2):
        raise ValueError(f"{CLARKY_COORDINATES}: expected 121 (x, y) rows, got {xy.shape}")
    return xy


@dataclasses.dataclass(frozen=True)
class Section:
    """What one packaged NeuralFoil table is made of."""

    name: str  # as in the CSV title
    out: str  # file name under DATA_DIR
    coordinates: Callable[[], np.ndarray]
    coordinates_text: str  # for the CSV header
    re_grid: np.ndarray
    n_crit: float
    symmetric: bool  # symmetrise cl (odd) and cd (even) in alpha
    used_by: str  # for the CSV title


SECTIONS = {
    "naca0012": Section(
        name="NACA 0012",
        out="naca0012_neuralfoil.csv",
        coordinates=naca4_symmetric_coordinates,
        coordinates_text="analytic NACA 0012 coordinates (open TE)",
        re_grid=RE_GRID,
        n_crit=N_CRIT,
        symmetric=True,
        used_by="stagedrone_jax.io.polar_files.default_polar()",
    ),
    "clarky": Section(
        name="Clark Y",
        out="clarky_neuralfoil.csv",
        coordinates=clarky_coordinates,
        coordinates_text="UIUC Clark Y coordinates (clarky_uiuc_coordinates.dat)",
        re_grid=np.geomspace(2.0e4, 2.0e6, 15),
        n_crit=7.0,
        symmetric=False,
        used_by='load_polar("clarky"), the default rotor.airfoil of a new config',
    ),
}


def neuralfoil_polar(
    re: float, section: Section = SECTIONS["naca0012"]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(alpha_deg, cl, cd, analysis_confidence) of ``section`` at Reynolds number ``re``."""
    import neuralfoil as nf

    a = ALPHA_NF_DEG
    out = nf.get_aero_from_coordinates(
        section.coordinates(),
        alpha=a,
        Re=np.full_like(a, re),
        n_crit=section.n_crit,
        model_size=MODEL_SIZE,
    )
    cl = np.asarray(out["CL"], float)
    cd = np.asarray(out["CD"], float)
    if section.symmetric:
        # The section is symmetric; enforce exact odd/even symmetry (removes ~1e-6 network noise).
        cl = 0.5 * (cl - cl[::-1])
        cd = 0.5 * (cd + cd[::-1])
    return a, cl, cd, np.asarray(out["analysis_confidence"], float)


def coordinates_file(path: pathlib.Path) -> Callable[[], np.ndarray]:
    """A loader of a Selig-ordered coordinate file, checked: one title line, then x y rows."""

    def load() -> np.ndarray:
        try:
            xy = np.loadtxt(path, skiprows=1, ndmin=2)
        except (OSError, ValueError) as err:
            raise SystemExit(
                f"{path}: not a coordinate file (title line, then x y rows): {err}"
            ) from None
        if xy.shape[1] != 2 or xy.shape[0] < 20:
            raise SystemExit(f"{path}: expected at least 20 rows of two numbers, got {xy.shape}")
        if not (np.all(xy[:, 0] >= -0.01) and np.all(xy[:, 0] <= 1.01)):
            raise SystemExit(f"{path}: x must lie in 0..1 (unit chord)")
        return xy

    return load


def custom_section(args: argparse.Namespace) -> Section:
    """The section of ``--coordinates``, at ``--n-crit`` over the ``--re-*`` grid."""
    path = args.coordinates
    if not 0.0 < args.n_crit <= 14.0:
        raise SystemExit(f"--n-crit {args.n_crit}: allowed 0 < n_crit <= 14")
    if not 0.0 < args.re_min < args.re_max or args.n_re < 2:
        raise SystemExit("--re-min, --re-max, --n-re: need 0 < re-min < re-max and n-re >= 2")
    if args.out is None:
        raise SystemExit("--coordinates needs --out PATH (the table is not packaged)")
    load = coordinates_file(path)
    load()  # fail before NeuralFoil is imported
    return Section(
        name=path.stem,
        out=str(args.out),
        coordinates=load,
        coordinates_text=f"coordinates {path.name}",
        re_grid=np.geomspace(args.re_min, args.re_max, args.n_re),
        n_crit=float(args.n_crit),
        symmetric=False,
        used_by=f'rotor.airfoil = "{args.out}"',
    )


def table_lines(section: Section, version: str, command: str | None = None) -> list[str]:
    """The CSV's lines (comment header, column header, rows) for ``section``."""
    custom = command is not None
    if command is None:
        command = (
            COMMAND if section.out == "naca0012_neuralfoil.csv" else f"{COMMAND} --airfoil clarky"
        )
    lines = [
        f"# {section.name} polar, full circle, for {section.used_by}",
        f"# Generated by: {command}",
        f"# NeuralFoil {version} (P. Sharpe and R. J. Hansman, arXiv:2503.16323, 2025;",
        "#   github.com/peterdsharpe/NeuralFoil, MIT licence), get_aero_from_coordinates,",
        f"#   model_size={MODEL_SIZE}, n_crit={section.n_crit:g}, free transition, Mach 0,",
        f"#   {section.coordinates_text}, alpha -20..20 deg step 0.5 deg.",
        f"# Beyond +-20 deg: Viterna-Corrigan (1981) extension, cd_max={CD_MAX:g}",
        "#   (stagedrone_jax.io.polar_files.viterna_extend); NeuralFoil standalone is not valid "
        "there.",
        "# Columns: re (Reynolds number, chord based), alpha_deg [deg], cl, cd",
        "re,alpha_deg,cl,cd",
    ]
    if custom:  # the packaged tables' headers stay as they were generated
        grid = section.re_grid
        lines.insert(-2, f"# Re {grid[0]:.3g}..{grid[-1]:.3g}, {len(grid)} log-spaced values.")
    for re in section.re_grid:
        a, cl, cd, conf = neuralfoil_polar(re, section)
        a_f, cl_f, cd_f = viterna_extend(a, cl, cd, cd_max=CD_MAX)
        cl4, cd0 = np.interp(4.0, a, cl), np.interp(0.0, a, cd)
        near = (a >= -5.0) & (a <= 15.0)  # a propeller section's working range
        print(
            f"Re {re:9.0f}: cl(4 deg) {cl4:.4f}  cd(0) {cd0:.5f}  clmax {cl.max():.3f}"
            f" at {a[np.argmax(cl)]:.1f} deg  min confidence {conf.min():.2f}"
            f" ({conf[near].min():.2f} within -5..15 deg)"
        )
        lines += [
            f"{re:.6g},{x:.4f},{y:.6f},{z:.6f}" for x, y, z in zip(a_f, cl_f, cd_f, strict=True)
        ]
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--airfoil", choices=sorted(SECTIONS), default="naca0012")
    parser.add_argument("--out", type=pathlib.Path, default=None)
    parser.add_argument("--coordinates", type=pathlib.Path, default=None, help="Selig .dat file")
    parser.add_argument("--n-crit", type=float, default=7.0, help="with --coordinates")
    parser.add_argument("--re-min", type=float, default=1.0e4, help="with --coordinates")
    parser.add_argument("--re-max", type=float, default=1.0e6, help="with --coordinates")
    parser.add_argument("--n-re", type=int, default=15, help="with --coordinates")
    args = parser.parse_args()
    from importlib.metadata import version as package_version

    if args.coordinates is not None:
        section = custom_section(args)
        command = (
            f"{COMMAND} --coordinates {args.coordinates} --n-crit {args.n_crit:g}"
            f" --re-min {args.re_min:g} --re-max {args.re_max:g} --n-re {args.n_re}"
        )
        out = args.out
    else:
        section = SECTIONS[args.airfoil]
        command = None
        out = args.out if args.out is not None else DATA_DIR / section.out
    lines = table_lines(section, package_version("neuralfoil"), command)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(out)  # a failed run leaves no half-written table
    print(f"wrote {out} ({len(lines)} lines)")


if __name__ == "__main__":
    main()
