"""Blade geometry readers (issue 15, "the polar and geometry formats people have"): APC PE0,
tables with named columns (r/R or metres / millimetres / inches), UIUC numbers, and the one entry
point ``rotor_from_geometry_file`` that picks the reader by content.

The real files are in tests/data (SOURCE.md there): APC's own ``16x8E-PERF.PE0`` and the UIUC
geometry files. Where two formats describe the same blade the rotors are compared leaf by leaf,
bit for bit where the numbers can be carried over exactly (same text, same unit), else to a few
ulps (a length divided by the tip radius). The expected PE0 numbers are read off the file's text
in this test (the first and last table rows, the RADIUS: and BLADES: lines), not from the reader.
No BEMT here: building a Rotor compiles nothing.
"""

from __future__ import annotations

import math
import pathlib
import tempfile

import jax
import numpy as np
import pytest
from conftest import TEST_DATA
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stagedrone_jax.io import geometry_files as gf
from stagedrone_jax.io.geometry_files import (
    GeometryFileError,
    read_apc_pe0,
    read_geometry_file,
    read_named_geometry,
    read_uiuc_geometry,
    rotor_from_geometry_file,
    rotor_from_uiuc_file,
)

PE0 = TEST_DATA / "uiuc_apc_electric_16x8" / "16x8E-PERF.PE0"
PE0_CONVERTED = TEST_DATA / "uiuc_apc_electric_16x8" / "apce_16x8_geom_from_pe0.txt"
#: the real UIUC-format files and their radii [m] (their SOURCE.md)
UIUC_FILES = {
    "apcsf_10x7": (TEST_DATA / "uiuc_apc_slow_flyer_10x7" / "apcsf_10x7_geom.txt", 0.127),
    "apcff_4.2x4": (TEST_DATA / "uiuc_apc_free_flight_4.2x4" / "apcff_4.2x4_geom.txt", 0.05334),
    "da4002": (TEST_DATA / "uiuc_da4002_9x6.75" / "da4002_9x6.75_geom_quadbemt.txt", 0.1143),
    "apce_16x8_converted": (PE0_CONVERTED, 0.2032),
}
N = 8  # stations: enough to compare rotors, cheap


def _leaves_equal(a, b):
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return len(la) == len(lb) and all(
        np.asarray(x).dtype == np.asarray(y).dtype
        and np.asarray(x).tobytes() == np.asarray(y).tobytes()
        for x, y in zip(la, lb, strict=True)
    )


def _leaves_close(a, b, rtol):
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=0)


def _uiuc_rows(path):
    """The UIUC file's rows as the text cells written in it (header dropped)."""
    lines = [ln.split() for ln in pathlib.Path(path).read_text().splitlines() if ln.strip()]
    return [cells[:3] for cells in lines[1:]]


def _pe0_text_rows():
    """The PE0 geometry table's rows as text cells, taken from the file independently of the
    reader: the 13-number rows between the units line and the first blank line after them."""
    lines = PE0.read_text().splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.split()[:1] == ["STATION"]) + 2
    rows = []
    for ln in lines[start:]:
        if not ln.strip():
            if rows:
                break
            continue
        rows.append(ln.split())
    return rows


def _write(path, text, newline="\n"):
    path.write_bytes(text.replace("\n", newline).encode("utf-8"))
    return path


# ---- APC PE0 ---------------------------------------------------------------------------------


def test_pe0_real_file_reads_apc_table_radius_and_blades():
    g = read_apc_pe0(PE0)
    assert g.format == "APC PE0" and g.n_blades == 2 and g.r_R.size == 38
    # RADIUS: 8.00 in (line 69), BLADES: 2 (line 71) of the file; the inch is 0.0254 m exactly
    assert g.radius_m == 8.00 * 0.0254 and (g.radius_line, g.n_blades_line) == (69, 71)
    # first and last rows of the table as printed: 1.4000 1.0256 ... 42.2773 and 8.0000 0.0157
    # ... 9.0654 (STATION, CHORD, TWIST = 1st, 2nd, 8th columns)
    assert (g.r_R[0], g.chord_R[0], g.beta_deg[0]) == (1.4 / 8.0, 1.0256 / 8.0, 42.2773)
    assert (g.r_R[-1], g.chord_R[-1], g.beta_deg[-1]) == (1.0, 0.0157 / 8.0, 9.0654)
    # the conversion written to the UIUC format by hand (5 decimals) agrees at every station
    r, c, b = read_uiuc_geometry(PE0_CONVERTED)
    np.testing.assert_allclose(g.r_R, r, atol=1e-5)
    np.testing.assert_allclose(g.chord_R, c, atol=1e-5)
    np.testing.assert_allclose(g.beta_deg, b, atol=1e-4)


def test_pe0_rotor_takes_radius_and_blades_from_the_file():
    rotor = rotor_from_geometry_file(PE0, n_stations=N)
    assert float(rotor.radius_m) == 0.2032 and float(rotor.n_blades) == 2.0
    # the same rotor as the hand conversion with the radius and count given, to its rounding
    ref = rotor_from_uiuc_file(PE0_CONVERTED, radius_m=0.2032, n_blades=2, n_stations=N)
    np.testing.assert_allclose(rotor.chord_R, ref.chord_R, atol=1e-5)
    # (resampled: r/R rounded to 5e-6 times the root's pitch slope, about 1500 deg per unit r/R)
    np.testing.assert_allclose(np.rad2deg(rotor.theta_rad), np.rad2deg(ref.theta_rad), atol=1e-2)
    # the caller may repeat what the file says (the radius within 0.1 %)
    again = rotor_from_geometry_file(PE0, radius_m=0.2032, n_blades=2, n_stations=N)
    assert _leaves_equal(again, rotor)
    assert float(rotor_from_geometry_file(PE0, radius_m=0.2031, n_stations=N).radius_m) == 0.2031


def test_pe0_and_named_inch_table_of_the_same_rows_give_the_same_rotor(tmp_path):
    """The PE0 table's STATION, CHORD, TWIST cells copied as text into a named-column table in
    inches (whitespace) and into a CSV in inches: the same rotor, bit for bit."""
    rows = _pe0_text_rows()
    assert len(rows) == 38 and all(len(r) == 13 for r in rows)
    body = "\n".join(f"{r[0]}  {r[1]}  {r[7]}" for r in rows)
    ws = _write(
        tmp_path / "apc16x8_in.txt", "# APC 16x8E, from its PE0\nr_in chord_in beta_deg\n" + body
    )
    csv_ = _write(
        tmp_path / "apc16x8_in.csv",
        "station (in),Chord [in],twist (°)\n" + "\n".join(f"{r[0]},{r[1]},{r[7]}" for r in rows),
        newline="\r\n",
    )
    ref = rotor_from_geometry_file(PE0, n_stations=N)
    for path in (ws, csv_):
        g = read_geometry_file(path)
        assert g.format == "named columns" and g.radius_m == 8.0 * 0.0254 and g.n_blades is None
        assert _leaves_equal(rotor_from_geometry_file(path, n_stations=N), ref)


def _pe0_edit(tmp_path, old, new, count=1):
    text = PE0.read_bytes().decode("utf-8")
    assert text.count(old) >= 1, old
    path = tmp_path / "edited-PERF.PE0"
    path.write_bytes(text.replace(old, new, count).encode("utf-8"))  # CRLF kept
    return path


def _raises(path, *fragments, reader=read_geometry_file, **kw):
    with pytest.raises(GeometryFileError) as info:
        reader(path, **kw)
    msg = str(info.value)
    assert str(path) in msg, msg
    for f in fragments:
        assert f in msg, (f, msg)
    return msg


def test_pe0_errors_name_file_and_line(tmp_path):
    # a table cell that is not a number (row 1 of the table is line 29)
    p = _pe0_edit(tmp_path, "1.4000      1.0256", "1.4000      1.02x6")
    _raises(p, "line 29", "1.02x6", "13 numbers")
    # a row cut short
    p = _pe0_edit(tmp_path, "      0.1557      0.3265", "")
    _raises(p, "line 29", "13 numbers")
    # a station beyond the radius: RADIUS 7 in makes r/R > 1 from STATION 7.1130 on (line 61)
    p = _pe0_edit(tmp_path, "RADIUS:  8.00", "RADIUS:  7.00")
    _raises(p, "line 61", "column STATION = 7.113", "[0, 1]", "RADIUS: 7 in on line 69")
    # a negative chord, a NaN twist, stations out of order
    p = _pe0_edit(tmp_path, "1.5000      1.0576", "1.5000     -1.0576")
    _raises(p, "line 30", "column CHORD = -1.0576", "0 < c/R <= 1")
    p = _pe0_edit(tmp_path, "40.3255", "    nan")
    _raises(p, "line 30", "column TWIST = nan", "finite")
    p = _pe0_edit(tmp_path, "      1.5000      1.0576", "      1.3000      1.0576")
    _raises(p, "line 30", "column STATION = 1.3", "increase strictly")
    # the units line says something other than inches / degrees
    p = _pe0_edit(tmp_path, "(IN)       (IN)", "(MM)       (IN)")
    _raises(p, "line 27", "STATION is in (MM)", "(IN)")
    # RADIUS: and BLADES: missing or not numbers
    p = _pe0_edit(tmp_path, " RADIUS:  8.00    PROPELLER RADIUS (IN)", "")
    _raises(p, "'RADIUS:' line", "none found")
    p = _pe0_edit(tmp_path, "BLADES:  2 ", "BLADES:  two ")
    _raises(p, "line 71", "BLADES: <number>")
    p = _pe0_edit(tmp_path, "BLADES:  2 ", "BLADES:  2.5 ")
    _raises(p, "line 71", "whole number >= 1")
    # a PE0 whose table header is gone (only the RADIUS: line left to recognise it by)
    p = _pe0_edit(tmp_path, "STATION     CHORD", "STATON      CHORD")
    _raises(p, "not an APC PE0 file", "STATION, CHORD and TWIST")


def test_caller_contradicting_the_file_is_an_error_naming_both(tmp_path):
    msg = _raises(
        PE0, "line 71", "2 blades", "n_blades = 3", reader=rotor_from_geometry_file, n_blades=3
    )
    assert "APC PE0" in msg
    _raises(
        PE0,
        "line 69",
        "0.2032 m",
        "radius_m = 0.3 m",
        reader=rotor_from_geometry_file,
        radius_m=0.3,
    )
    # a named table in metres states its radius by its last station
    rows = _uiuc_rows(UIUC_FILES["apcsf_10x7"][0])
    p = _write(
        tmp_path / "m.csv",
        "r_m,c_R,beta\n" + "\n".join(f"{float(r) * 0.127!r},{c},{b}" for r, c, b in rows),
    )
    _raises(
        p,
        f"line {len(rows) + 1}",
        "0.127 m",
        "radius_m = 0.2 m",
        reader=rotor_from_geometry_file,
        radius_m=0.2,
    )
    # a table in r/R needs the radius
    _raises(UIUC_FILES["apcsf_10x7"][0], "give radius_m", reader=rotor_from_geometry_file)
    # the caller's own values are checked as rotor_from_uiuc_file checks them
    with pytest.raises(ValueError, match="radius_m"):
        rotor_from_geometry_file(PE0, radius_m=math.nan)
    with pytest.raises(ValueError, match="whole number"):
        rotor_from_geometry_file(PE0, n_blades=0)


# ---- UIUC files through the entry point and as named tables ----------------------------------


@pytest.mark.parametrize("name", sorted(UIUC_FILES))
def test_uiuc_files_through_the_entry_point_and_as_named_tables(name, tmp_path):
    path, radius_m = UIUC_FILES[name]
    ref = rotor_from_uiuc_file(path, radius_m=radius_m, n_blades=2, n_stations=N)
    # the file itself (header r/R c/R beta), the same rows without the header, and as a CSV
    rows = _uiuc_rows(path)
    bare = _write(tmp_path / "bare.txt", "\n".join(" ".join(r) for r in rows))
    csv_ = _write(tmp_path / "g.csv", "r/R,c/R,beta_deg\n" + "\n".join(",".join(r) for r in rows))
    semi = _write(
        tmp_path / "g2.csv",
        '"r_R";"chord_R [-]";"Pitch (deg)"\n' + "\n".join(";".join(r) for r in rows),
        newline="\r\n",
    )
    for p in (path, bare, csv_, semi):
        assert _leaves_equal(rotor_from_geometry_file(p, radius_m=radius_m, n_stations=N), ref)
    # in metres and in millimetres with the pitch in radians: the radius from the last station,
    # the same rotor to rounding (a length divided by the tip radius)
    metres = _write(
        tmp_path / "m.csv",
        "# converted from UIUC\nr_m,chord_m,twist_deg\n"
        + "\n".join(f"{float(r) * radius_m!r},{float(c) * radius_m!r},{b}" for r, c, b in rows),
    )
    mm = _write(
        tmp_path / "mm.txt",
        "r (mm)   c (mm)   theta_rad\n"
        + "\n".join(
            f"{float(r) * radius_m * 1e3!r} {float(c) * radius_m * 1e3!r} "
            f"{math.radians(float(b))!r}"
            for r, c, b in rows
        ),
    )
    mixed = _write(  # the radius in millimetres, the chord in inches
        tmp_path / "mixed.csv",
        "radius_mm,chord_in,beta\n"
        + "\n".join(
            f"{float(r) * radius_m * 1e3!r},{float(c) * radius_m / 0.0254!r},{b}"
            for r, c, b in rows
        ),
    )
    for p in (metres, mm, mixed):
        g = read_geometry_file(p)
        assert g.radius_m == pytest.approx(radius_m, rel=1e-15)
        _leaves_close(rotor_from_geometry_file(p, n_stations=N), ref, rtol=1e-13)
    # a relative radius with the chord in inches: the chord divided by the caller's radius
    inch = _write(
        tmp_path / "in.csv",
        "r/R,chord_in,beta\n"
        + "\n".join(f"{r},{float(c) * radius_m / 0.0254!r},{b}" for r, c, b in rows),
    )
    _raises(inch, "line 1", "chord_in is a length", "give radius_m")
    _leaves_close(rotor_from_geometry_file(inch, radius_m=radius_m, n_stations=N), ref, 1e-13)


def test_uiuc_files_keep_the_uiuc_reader_and_its_messages(tmp_path):
    p = _write(tmp_path / "blade.txt", "0.15 0.1 20\n0.5 0.x 15\n1.0 0.1 10\n")
    msg = _raises(p, "line 2", "expected three numbers 'r/R c/R beta'", "0.x")
    assert "read as UIUC" in msg and "numeric" in msg and "APC PE0" in msg
    # with the UIUC header: the same reader (further cells on a row ignored, as before)
    text = "r/R c/R beta\n0.15 0.1 20 x\n0.5 0.08 15 y\n1.0 0.05 10 z\n"
    p = _write(tmp_path / "uiuc.txt", text)
    assert read_geometry_file(p).format == "UIUC r/R c/R beta"
    ref = rotor_from_uiuc_file(p, radius_m=0.1, n_stations=N)
    assert _leaves_equal(rotor_from_geometry_file(p, radius_m=0.1, n_stations=N), ref)
    p = _write(tmp_path / "uiuc_bad.txt", text.replace("0.08", "-0.08"))
    _raises(p, "line 3", "column c/R = -0.08", "0 < c/R <= 1", "their header")


# ---- named-column tables: errors --------------------------------------------------------------

GOOD = "r_m,chord_m,twist_deg\n0.02,0.012,30\n0.06,0.015,20\n0.10,0.010,12\n"


@pytest.mark.parametrize(
    "text, fragments",
    [
        # a cell that is not a number, a NaN, a negative chord, r out of order, out of range
        (GOOD.replace("0.015", "0.0l5"), ["line 3", "chord_m = '0.0l5' is not a number"]),
        (GOOD.replace("20", "nan"), ["line 3", "column twist_deg = nan", "finite"]),
        (GOOD.replace("0.015", "-0.015"), ["line 3", "column chord_m = -0.015", "0 < c/R"]),
        (GOOD.replace("0.06", "0.01"), ["line 3", "column r_m = 0.01", "increase strictly"]),
        (GOOD.replace("0.02,", "-0.02,"), ["line 2", "column r_m = -0.02", "the tip"]),
        (GOOD.replace("0.10,0.010", "0.0,0.010"), ["line 4", "last station is the tip"]),
        (GOOD.replace(",30", ",95"), ["line 2", "twist_deg = 95", "-90..90"]),
        (GOOD.replace("0.012", "0.2"), ["line 2", "chord_m = 0.2 (c/R = 2)", "c/R <= 1"]),
        # rows that do not match the header, too few stations
        (GOOD.replace("0.06,0.015,20", "0.06,0.015"), ["line 3", "2 cells", "names 3 columns"]),
        ("r_m,chord_m,twist_deg\n0.02,0.012,30\n0.10,0.010,12\n", ["at least 3 stations"]),
        # headers: a kind missing (the accepted names listed), a kind twice
        (GOOD.replace("twist_deg", "twist"), ["line 1", "no pitch column", "beta_deg, twist_deg"]),
        (GOOD.replace("chord_m", "r_in"), ["line 1", "two radius columns", "'r_m' and 'r_in'"]),
    ],
)
def test_named_table_errors_name_file_line_and_rule(tmp_path, text, fragments):
    p = _write(tmp_path / "blade.csv", text)
    _raises(p, *fragments)
    _raises(p, *fragments, reader=read_named_geometry)


def test_named_table_extra_columns_are_ignored_and_the_good_table_reads(tmp_path):
    g = read_geometry_file(_write(tmp_path / "ok.csv", GOOD))
    # r/R = r / 0.10 m, c/R = c / 0.10 m, as written
    np.testing.assert_allclose(g.r_R, [0.2, 0.6, 1.0], rtol=1e-15)
    np.testing.assert_allclose(g.chord_R, [0.12, 0.15, 0.10], rtol=1e-15)
    assert list(g.beta_deg) == [30.0, 20.0, 12.0] and g.radius_m == 0.10
    extra = "r_m,chord_m,twist_deg,airfoil\n" + "\n".join(
        f"{row},e63" for row in GOOD.splitlines()[1:]
    )
    g2 = read_geometry_file(_write(tmp_path / "extra.csv", extra))
    assert all(np.array_equal(a, b) for a, b in zip(g[:3], g2[:3], strict=True))


@pytest.mark.parametrize(
    "content, fragments",
    [
        (b"", ["line 1", "empty"]),
        (b"\n  \r\n\n", ["line 1", "empty"]),
        (b"r/R c/R beta\n0.2 0.1 20\x00\x01\n", ["line 2", "binary content"]),
        (b"\x89PNG\r\n\x1a\n\x00\x00", ["line 2", "binary content"]),
        (b"# only a comment\n# and another\n", ["only comments"]),
        # no header this reader knows: the formats tried and the accepted names
        (
            b"station chord twist\n0.1 0.02 30\n",
            ["line 1", "formats tried: APC PE0", "UIUC", "r_in, radius_in", "chord_mm"],
        ),
    ],
)
def test_entry_point_errors_for_files_of_no_format(tmp_path, content, fragments):
    p = tmp_path / "g.txt"
    p.write_bytes(content)
    _raises(p, *fragments)
    with pytest.raises(GeometryFileError):
        rotor_from_geometry_file(p, radius_m=0.1)


def test_every_accepted_name_is_documented_and_listed_in_the_error():
    doc = gf.__doc__.lower()
    listed = gf.ACCEPTED_COLUMNS.lower()
    for names in gf._NAMES.values():
        for name in names:
            assert f"``{name}``" in doc, name
            assert name in listed.replace(" (relative)", ""), name
    # and nothing is listed that the reader does not take
    shown = {n.strip() for part in listed.split(";") for n in part.split(":")[-1].split(",")}
    shown = {n.replace(" (relative)", "") for n in shown}
    assert shown == {n for names in gf._NAMES.values() for n in names}


def test_unknown_header_names_are_rejected_not_guessed(tmp_path):
    # a radius without a unit, or in a unit the reader does not take, is not read as r/R
    for header in ("r,chord_m,beta", "r_ft,chord_m,beta", "r/R,chord,beta"):
        p = _write(tmp_path / "h.csv", header + "\n0.2,0.01,20\n0.6,0.02,15\n1.0,0.01,10\n")
        with pytest.raises(GeometryFileError, match="accepted column names"):
            read_geometry_file(p, radius_m=0.1)


# ---- anything else: only the reader's own error, or a physical rotor -------------------------

_HEADERS = [
    "",
    "r/R c/R beta",
    "r_m,chord_m,twist_deg",
    "r (in)  chord (in)  beta (deg)",
    "r/R;chord_mm;theta_rad",
    "station chord twist",
    "      STATION     CHORD       TWIST",
    " RADIUS:  8.00",
]
_CELL = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(-0.5, 1.5).map(repr),
    st.sampled_from(["", "x", "nan", "1e999", "-0", "0x10", "1,5", '"0.2"', "BLADES:", "°"]),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.sampled_from(_HEADERS),
    st.lists(st.lists(_CELL, min_size=0, max_size=4), max_size=6),
    st.sampled_from([" ", ",", ";", "\t"]),
    st.binary(max_size=6) | st.just(b""),
    st.sampled_from([None, 0.1]),
)
def test_any_text_gives_the_readers_error_or_a_physical_rotor(header, rows, sep, junk, radius):
    text = header + "\n" + "\n".join(sep.join(r) for r in rows) + "\n"
    with tempfile.TemporaryDirectory() as d:
        path = pathlib.Path(d) / "g.txt"
        path.write_bytes(text.encode("utf-8") + junk)
        try:
            rotor = rotor_from_geometry_file(path, radius_m=radius, n_stations=6)
        except GeometryFileError as exc:
            assert str(path) in str(exc), str(exc)
            return
    chord, r = np.asarray(rotor.chord_R), np.asarray(rotor.r_R)
    assert np.all(np.isfinite(chord) & (chord > 0) & (chord <= 1))
    assert np.all((r > 0) & (r < 1)) and np.all(np.diff(r) > 0)
    assert np.all(np.abs(np.rad2deg(np.asarray(rotor.theta_rad))) <= 90)
    assert math.isfinite(float(rotor.radius_m)) and float(rotor.radius_m) > 0
