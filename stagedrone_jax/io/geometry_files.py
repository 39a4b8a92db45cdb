"""Blade geometry files: the UIUC Propeller Data Site format (``r/R c/R beta``)."""

from __future__ import annotations

import pathlib

import numpy as np

from stagedrone_jax.components.rotor import Rotor, tabulated_rotor

__all__ = ["GeometryFileError", "read_uiuc_geometry", "rotor_from_uiuc_file"]


class GeometryFileError(ValueError):
    """A blade geometry file could not be read; the message names the file and line."""


def read_uiuc_geometry(path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a UIUC Propeller Data Site geometry file: header ``r/R c/R beta``, then rows.

    Returns (r_R, c_R, beta_deg). Windows line ends are accepted. Source of the format:
    Brandt, Deters, Ananda, Dantsker & Selig, UIUC Propeller Data Site.
    """
    path = pathlib.Path(path)
    try:
        lines = path.read_text().splitlines()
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
    bad = np.nonzero(
        ~np.isfinite(arr).all(axis=1)
        | (arr[:, 0] < 0)
        | (arr[:, 0] > 1.0 + 1e-9)
        | np.concatenate([[False], np.diff(arr[:, 0]) <= 0])
    )[0]
    if bad.size:
        i = int(bad[0])
        raise GeometryFileError(
            f"{path}, line {linenos[i]}: r/R = {arr[i, 0]:g}: r/R must be finite and increase "
            "strictly within [0, 1]"
        )
    return arr[:, 0], arr[:, 1], arr[:, 2]


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def rotor_from_uiuc_file(path, *, radius_m, n_blades=2, n_stations: int = 24) -> Rotor:
    """Read a UIUC geometry file and build the :class:`Rotor`."""
    r, c, b = read_uiuc_geometry(path)
    return tabulated_rotor(r, c, b, radius_m=radius_m, n_blades=n_blades, n_stations=n_stations)
