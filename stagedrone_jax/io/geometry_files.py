"""Blade geometry files: the UIUC Propeller Data Site format (``r/R c/R beta``)."""

from __future__ import annotations

import pathlib

import numpy as np

from stagedrone_jax.components.rotor import Rotor, tabulated_rotor

__all__ = ["GeometryFileError", "read_uiuc_geometry", "rotor_from_uiuc_file"]


class GeometryFileError(ValueError):
    """A blade geometry file could not be read; the message names the file and line."""


#: (column, rule, what is allowed) per column of a geometry file, checked row by row
_COLUMNS = (
    ("r/R", lambda v: np.isfinite(v) & (v >= 0) & (v <= 1.0 + 1e-9), "must be finite, in [0, 1]"),
    (
        "c/R",
        lambda v: np.isfinite(v) & (v > 0) & (v <= 1.0),
        "the chord must be finite and 0 < c/R <= 1 (a chord longer than the radius is no blade)",
    ),
    (
        "beta",
        lambda v: np.isfinite(v) & (np.abs(v) <= 90.0),
        "the blade pitch must be finite, within -90..90 deg",
    ),
)


def read_uiuc_geometry(path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a UIUC Propeller Data Site geometry file: header ``r/R c/R beta``, then rows.

    Returns (r_R, c_R, beta_deg). Windows line ends are accepted. Source of the format:
    Brandt, Deters, Ananda, Dantsker & Selig, UIUC Propeller Data Site.

    Raises:
        GeometryFileError: naming the file, line and column: a row that is not three numbers,
            fewer than 3 stations, r/R outside [0, 1] or not strictly increasing, a chord c/R
            outside (0, 1], a pitch beta outside -90..90 deg, or any value not finite.
    """
    path = pathlib.Path(path)
    try:
        lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as exc:
        raise GeometryFileError(f"{path}: cannot read blade geometry file ({exc})") from None
    rows, linenos = [], []
    for lineno, line in enumerate(lines, 1):
        text = line.strip()
        if not text:
            continue
        parts = text.split()
        if lineno == 1 and not _is_number(parts[0]):
            continue  # header
        if len(parts) < 3 or not all(_is_number(p) for p in parts[:3]):
            raise GeometryFileError(
                f"{path}, line {lineno}: expected three numbers 'r/R c/R beta', got {text!r}"
            )
        rows.append([float(p) for p in parts[:3]])
        linenos.append(lineno)
    if len(rows) < 3:
        raise GeometryFileError(f"{path}: needs at least 3 stations, found {len(rows)}")
    arr = np.array(rows)
    for j, (name, ok, allowed) in enumerate(_COLUMNS):
        with np.errstate(invalid="ignore"):
            bad = np.nonzero(~ok(arr[:, j]))[0]
        if bad.size:
            i = int(bad[0])
            raise GeometryFileError(
                f"{path}, line {linenos[i]}: column {name} = {arr[i, j]:g}: {allowed}"
            )
    bad = np.nonzero(np.diff(arr[:, 0]) <= 0)[0]
    if bad.size:
        i = int(bad[0]) + 1
        raise GeometryFileError(
            f"{path}, line {linenos[i]}: column r/R = {arr[i, 0]:g}: r/R must increase strictly "
            f"(the line before has {arr[i - 1, 0]:g})"
        )
    return arr[:, 0], arr[:, 1], arr[:, 2]


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def rotor_from_uiuc_file(path, *, radius_m, n_blades=2, n_stations: int = 24) -> Rotor:
    """Read a UIUC geometry file and build the :class:`Rotor`.

    Raises :class:`GeometryFileError` for the file (see :func:`read_uiuc_geometry`) and
    ValueError for a radius that is not finite and > 0 or a blade count that is not a whole
    number >= 1."""
    r, c, b = read_uiuc_geometry(path)
    return tabulated_rotor(r, c, b, radius_m=radius_m, n_blades=n_blades, n_stations=n_stations)
