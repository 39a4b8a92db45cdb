"""Battery pack mass models (stagedrone_jax.components.pack).

Reference values: Kim & Son, Drones 2025, 9(9), 616, sec. 2.2 (W3/W4/W6 coefficients, R^2,
residual std); catalogue: SizingLab/droneapp-legacy Batteries_Data_2.csv (Apache-2.0), shipped as
stagedrone_jax/data/batteries/lipo_packs_droneapp.csv.
"""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from stagedrone_jax.app.fit_battery import fit_battery_command, format_fit_table, plot_fit
from stagedrone_jax.components.pack import (
    PackMassModel,
    energy_density_pack_model,
    paper_pack_model,
    paper_source,
)
from stagedrone_jax.io.pack_files import (
    DRONEAPP_CATALOGUE,
    CatalogueError,
    fit_catalogue,
    load_models,
    paper_vs_catalogue,
    read_catalogue,
    save_models,
)


def test_paper_fits_hand_computed():
    # W6 = 7e-10 x^2 + 1.4e-4 x + 0.033 etc., evaluated by hand.
    cases = {
        6: [(5000, 7e-10 * 25e6 + 1.4e-4 * 5000 + 0.033), (16000, 0.1792 + 2.24 + 0.033)],
        4: [(8000, 0.1152 + 0.8 + 0.012), (2200, 1.8e-9 * 2200**2 + 0.22 + 0.012)],
        3: [(2200, 1.5e-9 * 2200**2 + 0.176 + 0.011), (5000, 0.0375 + 0.4 + 0.011)],
    }
    for cells, pts in cases.items():
        m = paper_pack_model(cells)
        assert m.cells == cells
        assert float(m.nominal_voltage_V) == pytest.approx(cells * 3.7)
        for cap, mass in pts:
            assert float(m.mass_kg(cap)) == pytest.approx(mass, rel=1e-12)
    assert float(paper_pack_model(6).mass_kg(5000)) == pytest.approx(0.7505)
    assert float(paper_pack_model(4).r2) == pytest.approx(0.97)
    assert float(paper_pack_model(3).residual_std_kg) == pytest.approx(0.034)
    assert float(paper_pack_model(6).residual_std_kg) == pytest.approx(0.056)
    assert "Drones 2025" in paper_source(6)


def test_paper_model_rejects_other_cells():
    with pytest.raises(ValueError, match=r"\[3, 4, 6\]"):
        paper_pack_model(5)


def test_energy_density_model():
    m = energy_density_pack_model(cells=4)
    # 8 Ah * 14.8 V / 130 Wh/kg; the paper says this overestimates a 4S 8000 mAh pack by 56.49 %.
    assert float(m.mass_kg(8000)) == pytest.approx(8 * 14.8 / 130)
    assert float(m.specific_energy_Wh_per_kg(3000)) == pytest.approx(130.0)
    m2 = energy_density_pack_model(200.0, cells=6)
    assert float(m2.mass_kg(10000)) == pytest.approx(10 * 22.2 / 200)


@pytest.mark.parametrize("cells", [3, 4, 6])
def test_inverse_round_trip_and_gradient(cells):
    m = paper_pack_model(cells)
    caps = jnp.array([100.0, 1000.0, 4321.0, 12000.0, 30000.0])
    back = m.capacity_mAh(m.mass_kg(caps))
    np.testing.assert_allclose(back, caps, rtol=1e-12)
    f = jax.grad(lambda w: m.capacity_mAh(w))
    for w in (0.1, 0.5, 2.0):
        h = 1e-6
        fd = (m.capacity_mAh(w + h) - m.capacity_mAh(w - h)) / (2 * h)
        assert float(f(w)) == pytest.approx(float(fd), rel=1e-7)
        # dC/dW = 1 / (dW/dC)
        c = m.capacity_mAh(w)
        assert float(f(w)) == pytest.approx(1.0 / float(2 * m.a_kg_per_mAh2 * c + m.b_kg_per_mAh))


def test_inverse_below_intercept_and_linear_and_concave():
    m = paper_pack_model(6)
    w = jnp.array([0.0, 0.01, 0.033])
    assert np.all(np.asarray(m.capacity_mAh(w)) == 0.0)
    g = jax.vmap(jax.grad(m.capacity_mAh))(w)
    assert np.all(np.isfinite(g)) and np.all(np.asarray(g) == 0.0)
    lin = energy_density_pack_model(cells=3)  # a = 0: the root must not divide by a
    assert float(lin.capacity_mAh(lin.mass_kg(2200.0))) == pytest.approx(2200.0, rel=1e-12)
    assert np.isfinite(float(jax.grad(lin.capacity_mAh)(0.2)))
    con = PackMassModel(-1e-9, 1e-4, 0.01, 3.7, (0.0, 1e4), 0.01, 0.9, cells=3)
    assert float(con.capacity_mAh(con.mass_kg(20000.0))) == pytest.approx(20000.0, rel=1e-12)
    # beyond the parabola's top (C = 50000 mAh, 2.51 kg): the vertex, finite gradient
    assert float(con.capacity_mAh(3.0)) == pytest.approx(50000.0)
    assert np.isfinite(float(jax.grad(con.capacity_mAh)(3.0)))


def test_jit_vmap_over_models():
    models = [paper_pack_model(c) for c in (3, 4, 6)]
    # cells is an array like every other number, so models of different cell counts batch
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *models)
    out = jax.vmap(lambda m: m.mass_kg(5000.0))(stacked)
    np.testing.assert_allclose(out, [float(m.mass_kg(5000.0)) for m in models], rtol=1e-14)
    volts = jax.vmap(lambda m: m.nominal_voltage_V)(stacked)
    np.testing.assert_allclose(volts, [3 * 3.7, 4 * 3.7, 6 * 3.7], rtol=1e-15)
    jm = jax.jit(lambda m, w: m.capacity_mAh(w))
    assert float(jm(models[2], 0.75)) == pytest.approx(float(models[2].capacity_mAh(0.75)))


#: what pack.py's docstring and data/batteries/SOURCE.md state about the droneapp file (each is
#: checked below against the raw file read with the csv module, not through the package)
_DOC_PACK_COUNTS = {1: 36, 2: 20, 3: 33, 4: 31, 5: 11, 6: 34, 7: 5, 8: 8, 9: 3, 10: 6}
_DOC_CONCAVE_A = {3: -6.7e-10, 4: -4.1e-10, 6: -3.7e-10}  # kg/mAh^2, pack.py docstring
_DOC_PAPER_MEAN_EXCESS = {3: 0.185, 4: 0.171, 6: 0.113}  # paper fit / catalogue - 1, pack.py
_DOC_PAPER_MEDIAN_RATIO = {3: 1.168, 4: 1.144, 6: 1.080}
_DOC_PAPER_R2 = {3: 0.73, 4: 0.29, 6: 0.80}
#: the paper's printed coefficients (a, b, c) of eqs 11-13 (Kim & Son 2025, sec. 2.2)
_PAPER_PRINTED = {3: (1.5e-9, 8e-5, 0.011), 4: (1.8e-9, 10e-5, 0.012), 6: (7e-10, 1.4e-4, 0.033)}


def test_fit_droneapp_catalogue():
    """Every expected figure comes from the raw file (csv module + numpy.polyfit), none from the
    package's output; the figures the docs quote are checked against that recomputation."""
    raw_cells, raw_cap, _ = _droneapp_raw()
    by_hand = _droneapp_by_hand()
    counts = {int(n): int((raw_cells == n).sum()) for n in set(raw_cells.tolist())}
    assert counts == _DOC_PACK_COUNTS  # the docs' counts are the file's
    cat = read_catalogue(DRONEAPP_CATALOGUE)
    assert len(cat.cells) == len(raw_cells)
    fit = fit_catalogue(DRONEAPP_CATALOGUE)
    # cell counts with fewer than 4 packs (fit_packs docstring) are skipped, each with a warning
    skipped = sorted(n for n, k in counts.items() if k < 4)
    assert skipped == [9]
    assert sorted(fit) == sorted(by_hand) == sorted(n for n, k in counts.items() if k >= 4)
    for n in skipped:
        assert any(w.startswith(f"{n}S:") and "not fitted" in w for w in fit.warnings)
    assert fit.n_used == sum(counts[n] for n in by_hand)
    assert fit.n_used == sum(i["n_packs"] for i in fit.info.values())
    for cells, (a, b, c, r2, std) in by_hand.items():
        m = fit[cells]
        assert fit.info[cells]["n_packs"] == counts[cells]
        sel = raw_cap[raw_cells == cells]
        lo, hi = np.asarray(m.capacity_range_mAh)
        assert (lo, hi) == (sel.min(), sel.max())
        assert float(m.a_kg_per_mAh2) == pytest.approx(a, rel=1e-8, abs=1e-16)
        assert float(m.b_kg_per_mAh) == pytest.approx(b, rel=1e-9)
        assert float(m.c_kg) == pytest.approx(c, rel=1e-8, abs=1e-12)
        assert float(m.r2) == pytest.approx(r2, rel=1e-10)
        assert float(m.residual_std_kg) == pytest.approx(std, rel=1e-9)
        if a < 0:  # a concave fit says where it peaks (fit_packs docstring)
            assert any(w.startswith(f"{cells}S:") and "peak" in w for w in fit.warnings)
    # the concave 3S/4S/6S fits the pack.py docstring quotes (to its two digits)
    for cells, a_doc in _DOC_CONCAVE_A.items():
        assert by_hand[cells][0] == pytest.approx(a_doc, abs=0.051e-10)
    only = fit_catalogue(DRONEAPP_CATALOGUE, cells=[4, 6])
    assert sorted(only) == [4, 6]


def _droneapp_raw():
    """(cells, capacity_mAh, mass_kg) of the droneapp file, read with the csv module."""
    import csv

    with DRONEAPP_CATALOGUE.open(encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh, delimiter=";"))
    cells = np.array([round(float(r["Voltage_V"]) / 3.7) for r in rows])
    cap = np.array([float(r["Capacity_mAh"]) for r in rows])
    mass = np.array([float(r["Weight_g"]) for r in rows]) / 1000.0
    return cells, cap, mass


def _droneapp_by_hand():
    """cells -> (a, b, c, R^2, residual std) of numpy.polyfit on each cell count of >= 4 packs."""
    cells, cap, mass = _droneapp_raw()
    out = {}
    for n in sorted(set(cells.tolist())):
        x, y = cap[cells == n], mass[cells == n]
        if len(x) < 4:
            continue
        a, b, c = np.polyfit(x, y, 2)
        res = y - np.polyval([a, b, c], x)
        r2 = 1 - (res @ res) / ((y - y.mean()) @ (y - y.mean()))
        out[n] = (a, b, c, r2, math.sqrt(res @ res / (len(x) - 3)))
    return out


def _paper_on_raw():
    """cells -> (n, mean ratio, median ratio, R^2) of the paper's printed fits on the raw file."""
    cells, cap, mass = _droneapp_raw()
    out = {}
    for n, coef in _PAPER_PRINTED.items():
        x, y = cap[cells == n], mass[cells == n]
        pred = np.polyval(coef, x)
        r2 = 1.0 - ((y - pred) @ (y - pred)) / ((y - y.mean()) @ (y - y.mean()))
        out[n] = (len(x), (pred / y).mean(), np.median(pred / y), r2)
    return out


def test_paper_heavier_than_catalogue():
    """Field note: the paper's fits predict packs 11-18 % heavier than the droneapp catalogue."""
    cmp = paper_vs_catalogue(DRONEAPP_CATALOGUE)
    assert sorted(cmp) == [3, 4, 6]
    # recomputed from the paper's printed coefficients (eqs 11-13) on the raw file
    for n, (count, mean, median, r2) in _paper_on_raw().items():
        assert cmp[n]["n"] == count
        assert cmp[n]["mean_ratio"] == pytest.approx(mean, rel=1e-12)
        assert cmp[n]["median_ratio"] == pytest.approx(median, rel=1e-12)
        assert cmp[n]["r2"] == pytest.approx(r2, rel=1e-10)
        # the figures pack.py's docstring quotes, to the digits it prints
        assert mean - 1.0 == pytest.approx(_DOC_PAPER_MEAN_EXCESS[n], abs=5e-4)
        assert median == pytest.approx(_DOC_PAPER_MEDIAN_RATIO[n], abs=5e-4)
        assert r2 == pytest.approx(_DOC_PAPER_R2[n], abs=5e-3)
        assert 1.10 < mean < 1.19  # the "11-18 %" above


def _write_synthetic(path, coefs, rng, noise_kg=0.0, voltage=False):
    rows = ["voltage_V,capacity_mAh,mass_g" if voltage else "cells,capacity_mAh,mass_g"]
    truth = {}
    for cells, (a, b, c) in coefs.items():
        cap = rng.uniform(500, 20000, size=40)
        mass = a * cap**2 + b * cap + c + noise_kg * rng.standard_normal(cap.size)
        truth[cells] = (cap, mass)
        lead = f"{cells * 3.7:.1f}" if voltage else str(cells)
        rows += [f"{lead},{float(x)!r},{float(1000 * y)!r}" for x, y in zip(cap, mass, strict=True)]
    path.write_text("\n".join(rows) + "\n")
    return truth


@pytest.mark.parametrize("voltage", [False, True])
def test_synthetic_catalogue_recovers_coefficients(tmp_path, voltage):
    coefs = {3: (1.5e-9, 8e-5, 0.011), 6: (7e-10, 1.4e-4, 0.033), 12: (-2e-10, 3e-4, 0.1)}
    p = tmp_path / "synthetic.csv"
    _write_synthetic(p, coefs, np.random.default_rng(0), voltage=voltage)
    fit = fit_catalogue(p)
    assert sorted(fit) == [3, 6, 12]
    for cells, (a, b, c) in coefs.items():
        m = fit[cells]
        assert float(m.a_kg_per_mAh2) == pytest.approx(a, rel=1e-7)
        assert float(m.b_kg_per_mAh) == pytest.approx(b, rel=1e-8)
        assert float(m.c_kg) == pytest.approx(c, rel=1e-6, abs=1e-10)
        assert float(m.r2) == pytest.approx(1.0, abs=1e-12)


def test_synthetic_noise_statistics(tmp_path):
    rng = np.random.default_rng(1)
    p = tmp_path / "noisy.csv"
    truth = _write_synthetic(p, {4: (1.8e-9, 1e-4, 0.012)}, rng, noise_kg=0.03)
    m = fit_catalogue(p)[4]
    cap, mass = truth[4]
    resid = mass - np.asarray(m.mass_kg(cap))
    assert float(m.residual_std_kg) == pytest.approx(math.sqrt(resid @ resid / (len(cap) - 3)))
    r2 = 1 - resid @ resid / ((mass - mass.mean()) ** 2).sum()
    assert float(m.r2) == pytest.approx(r2)
    assert 0.02 < float(m.residual_std_kg) < 0.04


def test_malformed_catalogues(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("cells,capacity_mAh,mass_g\n3,2200,180\n3,22OO,181\n")
    with pytest.raises(CatalogueError, match=r"bad\.csv:3: column 'capacity_mAh'.*22OO"):
        fit_catalogue(p)
    p.write_text("cells,capacity_mAh,weight\n3,2200,180\n")
    with pytest.raises(CatalogueError, match=r"bad\.csv:1: missing column.*mass_g"):
        read_catalogue(p)
    p.write_text("cells,capacity_mAh,mass_g\n3,2200,180\n\n3,2300,\n")
    with pytest.raises(CatalogueError, match=r"bad\.csv:4: column 'mass_g': missing value"):
        read_catalogue(p)
    p.write_text("cells,capacity_mAh,mass_g\n3.5,2200,180\n")
    with pytest.raises(CatalogueError, match=r"bad\.csv:2: column 'cells'"):
        read_catalogue(p)
    p.write_text("Voltage_V;Capacity_mAh;Weight_g\n11.1;-5;180\n")
    with pytest.raises(CatalogueError, match=r"bad\.csv:2: column 'Capacity_mAh': expected > 0"):
        read_catalogue(p)
    with pytest.raises(CatalogueError, match="missing.csv"):
        read_catalogue(tmp_path / "missing.csv")
    assert issubclass(CatalogueError, ValueError)


def test_json_round_trip(tmp_path):
    fit = fit_catalogue(DRONEAPP_CATALOGUE, cells=[3, 6])
    models = {**fit, 4: paper_pack_model(4), 5: energy_density_pack_model(cells=5)}
    path = save_models(models, tmp_path / "sub" / "models.json", info=fit.info)
    doc = json.loads(path.read_text())  # standard JSON: no NaN / Infinity tokens
    assert "NaN" not in path.read_text() and "Infinity" not in path.read_text()
    assert sorted(doc["models"]) == ["3", "4", "5", "6"]
    back = load_models(path)
    assert sorted(back) == [3, 4, 5, 6]
    caps = np.array([1000.0, 5000.0, 12000.0])
    for k, m in models.items():  # every model, whatever its kind, computes the same masses
        b = back[k]
        assert int(b.cells) == int(m.cells)
        for name in ("a_kg_per_mAh2", "b_kg_per_mAh", "c_kg", "cell_voltage_V"):
            np.testing.assert_array_equal(getattr(b, name), getattr(m, name), err_msg=name)
        np.testing.assert_array_equal(np.asarray(b.mass_kg(caps)), np.asarray(m.mass_kg(caps)))
    info = doc["models"]
    by_hand = _droneapp_by_hand()
    raw_cells, raw_cap, _ = _droneapp_raw()
    for k in (3, 6):  # where a fit came from travels with it in the file
        b, m = back[k], models[k]
        assert info[str(k)]["n_packs"] == fit.info[k]["n_packs"] == int((raw_cells == k).sum())
        assert info[str(k)]["source"] == fit.info[k]["source"]
        for name in ("a_kg_per_mAh2", "b_kg_per_mAh", "c_kg", "cell_voltage_V", "r2"):
            np.testing.assert_array_equal(getattr(b, name), getattr(m, name), err_msg=name)
        np.testing.assert_array_equal(b.capacity_range_mAh, m.capacity_range_mAh)
        np.testing.assert_array_equal(b.residual_std_kg, m.residual_std_kg)
        # and the file holds the least-squares fit recomputed by hand (numpy.polyfit)
        a, bb, c, r2, std = by_hand[k]
        assert info[str(k)]["a_kg_per_mAh2"] == pytest.approx(a, rel=1e-8, abs=1e-16)
        assert info[str(k)]["b_kg_per_mAh"] == pytest.approx(bb, rel=1e-9)
        assert info[str(k)]["c_kg"] == pytest.approx(c, rel=1e-8, abs=1e-12)
        sel = raw_cap[raw_cells == k]
        np.testing.assert_array_equal(b.capacity_range_mAh, [sel.min(), sel.max()])
        assert float(b.r2) == pytest.approx(r2, rel=1e-10)
        assert float(b.residual_std_kg) == pytest.approx(std, rel=1e-9)
    assert not list((tmp_path / "sub").glob("*.tmp"))  # atomic write left no temp file
    (tmp_path / "junk.json").write_text('{"a": 1}')
    with pytest.raises(ValueError, match="junk.json"):
        load_models(tmp_path / "junk.json")


def test_plot_and_command(tmp_path):
    p = tmp_path / "synthetic.csv"
    _write_synthetic(p, {4: (1.8e-9, 1e-4, 0.012)}, np.random.default_rng(2), noise_kg=0.03)
    fit = fit_catalogue(p)
    png = plot_fit(fit, p, tmp_path / "fig5.png", reference={4: paper_pack_model(4)})
    assert png.stat().st_size > 10_000
    summary = fit_battery_command(DRONEAPP_CATALOGUE, tmp_path / "out")
    assert (tmp_path / "out" / "battery_models.json").is_file()
    assert (tmp_path / "out" / "battery_fit.png").stat().st_size > 10_000
    json.dumps(summary, allow_nan=False)
    s6 = summary["cells"][6]
    raw_cells, raw_cap, _ = _droneapp_raw()
    sel = raw_cap[raw_cells == 6]
    assert s6["n"] == len(sel) and s6["capacity_range_mAh"] == [sel.min(), sel.max()]
    assert s6["paper_mean_ratio"] == pytest.approx(_paper_on_raw()[6][1], rel=1e-12)
    assert summary["cells"][1]["paper_mean_ratio"] is None
    assert load_models(summary["models_json"]).keys() == fit_catalogue(DRONEAPP_CATALOGUE).keys()
    table = format_fit_table(summary)
    assert "6S" in table and "warning: 9S" in table and "0.991" in table


@pytest.mark.parametrize("cell_voltage_V", [3.7, 4.2])
def test_energy_density_config_keeps_the_stated_specific_energy(tmp_path, cell_voltage_V):
    # a config's 130 Wh/kg is 130 Wh/kg at its own cell voltage (it used to be scaled by V/3.7)
    from stagedrone_jax._resources import CONFIGS_DIR
    from stagedrone_jax.io.builders import build_pack
    from stagedrone_jax.io.config import load_config

    text = (CONFIGS_DIR / "paper_7kg.toml").read_text()
    text = text.replace(
        'model = "paper"                # paper\'s W6 fit',
        'model = "energy_density"\nenergy_density_Wh_kg = 130.0\n'
        f"cell_voltage_V = {cell_voltage_V}",
    )
    path = tmp_path / "ed.toml"
    path.write_text(text)
    pack = build_pack(load_config(path))
    for cap in (1000.0, 16000.0):
        energy_Wh = cap / 1000.0 * 6 * cell_voltage_V  # closed form: Ah x nominal volts
        assert float(pack.mass_kg(cap)) == pytest.approx(energy_Wh / 130.0, rel=1e-12)
        assert float(pack.specific_energy_Wh_per_kg(cap)) == pytest.approx(130.0, rel=1e-12)


# ---- validity of a pack model: data range, turning point, specific energy (issue 18) ---------

ISSUE18_CATALOGUE = (
    __import__("pathlib").Path(__file__).parent / "data" / "issue18_6s_8packs" / "packs_6s.csv"
)


def test_paper_model_validity_flags():
    m = paper_pack_model(6)  # range assumed: the droneapp 6S packs, 1800-30000 mAh
    caps = jnp.array([0.0, 1000.0, 1800.0, 5000.0, 30000.0, 30001.0, jnp.nan])
    np.testing.assert_array_equal(m.outside_data(caps), [0, 1, 0, 0, 0, 1, 1])
    assert not np.any(np.asarray(m.past_turning_point(caps[:-1])))  # a > 0: no turning point
    assert float(m.turning_point_mAh) == math.inf
    # by hand: 5 Ah * 22.2 V / (7e-10 * 25e6 + 1.4e-4 * 5000 + 0.033 = 0.7505 kg)
    assert float(m.specific_energy_Wh_kg(5000.0)) == pytest.approx(5 * 22.2 / 0.7505, rel=1e-12)
    assert not np.any(np.asarray(m.implausible_specific_energy(caps[:-1])))
    assert m.chemistry == "LiPo" and m.specific_energy_bound_Wh_kg == 250.0
    # a constant specific energy above the LiPo bound, below the Li-ion one
    lipo = energy_density_pack_model(280.0, cells=6)
    liion = energy_density_pack_model(280.0, cells=6, chemistry="Li-ion")
    assert bool(lipo.implausible_specific_energy(5000.0))
    assert not bool(liion.implausible_specific_energy(5000.0))
    assert not bool(lipo.implausible_specific_energy(0.0))  # no pack: an unused stage
    assert not bool(lipo.outside_data(1e7))  # unbounded range
    with pytest.raises(ValueError, match="chemistry = 'NiMH': allowed 'LiPo', 'Li-ion'"):
        PackMassModel(7e-10, 1.4e-4, 0.033, chemistry="NiMH")
    # defaults: range unknown (0, inf), statistics unknown; existing constructors unchanged
    d = PackMassModel(7e-10, 1.4e-4, 0.033)
    assert np.asarray(d.capacity_range_mAh).tolist() == [0.0, math.inf]
    assert math.isnan(float(d.r2)) and float(d.cell_voltage_V) == 3.7


def _issue18_by_hand():
    """Least-squares quadratic of the issue-18 catalogue with numpy.polyfit on the raw file
    (csv module, not our reader or fitter); returns (a, b, c) in kg/mAh^2, kg/mAh, kg."""
    import csv

    with ISSUE18_CATALOGUE.open() as fh:
        rows = list(csv.DictReader(fh, delimiter=";"))
    cap = np.array([float(r["Capacity_mAh"]) for r in rows])
    mass = np.array([float(r["Weight_g"]) for r in rows]) / 1000.0
    assert len(rows) == 8 and {float(r["Voltage_V"]) for r in rows} == {22.2}
    assert (cap.min(), cap.max()) == (1800.0, 22000.0)
    return np.polyfit(cap, mass, 2)


def test_issue18_catalogue_fit_is_flagged_past_its_data():
    """Issue 18: an 8-pack 6S catalogue (1.8-22 Ah) fits a < 0; a sweep then used a "49.9 Ah pack
    of 3.84 kg (288 Wh/kg)". The fit is accepted (its mass increases over its data), so the
    model itself must say that such a pack is outside the data, past the turning point and of
    implausible specific energy."""
    fit = fit_catalogue(ISSUE18_CATALOGUE)
    m = fit[6]
    a, b, c = _issue18_by_hand()
    assert float(m.a_kg_per_mAh2) == pytest.approx(a, rel=1e-9) and a < 0
    assert float(m.b_kg_per_mAh) == pytest.approx(b, rel=1e-9)
    assert float(m.c_kg) == pytest.approx(c, rel=1e-8)
    assert np.asarray(m.capacity_range_mAh).tolist() == [1800.0, 22000.0]
    from stagedrone_jax.components.pack import pack_model_problem

    assert pack_model_problem(m) is None  # usable inside its data
    # the issue's numbers: the fit peaks at 49.9 Ah, 3.84 kg, 288 Wh/kg
    c_star = float(m.turning_point_mAh)
    assert c_star == pytest.approx(-b / (2 * a), rel=1e-9)
    assert c_star == pytest.approx(49900.0, abs=50.0)
    assert float(m.mass_kg(c_star)) == pytest.approx(3.84, abs=0.005)
    assert float(m.specific_energy_Wh_kg(c_star)) == pytest.approx(288.0, abs=0.5)
    assert any("6S: a < 0" in w and f"{c_star:.0f} mAh" in w for w in fit.warnings)
    # a pack heavier than the peak: the inverse returns the turning point, and it is flagged
    sized = m.capacity_mAh(5.0)
    assert float(sized) == pytest.approx(c_star, rel=1e-12)
    for flag in (m.past_turning_point, m.outside_data, m.implausible_specific_energy):
        assert bool(flag(sized)), flag.__name__
    # inside its data nothing is flagged
    inside = jnp.array([1800.0, 10000.0, 22000.0])
    for flag in (m.past_turning_point, m.outside_data, m.implausible_specific_energy):
        assert not np.any(np.asarray(flag(inside))), flag.__name__
    # plain, jit and vmap agree
    caps = jnp.array([0.0, 1800.0, 22000.0, 30000.0, c_star * (1 - 1e-6), float(sized), 6e4])
    want = np.array([0, 0, 0, 0, 0, 1, 1], bool)
    np.testing.assert_array_equal(m.past_turning_point(caps), want)
    for name in ("past_turning_point", "outside_data", "implausible_specific_energy"):
        plain = np.asarray(getattr(m, name)(caps))
        jitted = jax.jit(lambda mm, cc, name=name: getattr(mm, name)(cc))(m, caps)
        mapped = jax.vmap(getattr(m, name))(caps)
        np.testing.assert_array_equal(jitted, plain)
        np.testing.assert_array_equal(mapped, plain)
    np.testing.assert_array_equal(m.outside_data(caps), [0, 0, 0, 1, 1, 1, 1])


def test_specific_energy_gradient_and_batched_models():
    m = fit_catalogue(ISSUE18_CATALOGUE)[6]
    f = jax.grad(lambda c: m.specific_energy_Wh_kg(c))
    for cap in (2000.0, 15000.0, 40000.0):
        h = 1e-2
        fd = (m.specific_energy_Wh_kg(cap + h) - m.specific_energy_Wh_kg(cap - h)) / (2 * h)
        assert float(f(cap)) == pytest.approx(float(fd), rel=1e-6)
    # where the model mass is <= 0 (far past the peak): inf (implausible), finite gradient
    far = 4.0 * float(m.turning_point_mAh)  # m(4 C*) = 2 b^2 / a + c < 0 for a < 0
    assert float(m.mass_kg(far)) < 0
    assert float(m.specific_energy_Wh_kg(far)) == math.inf
    assert bool(m.implausible_specific_energy(far))
    assert np.isfinite(float(f(far)))
    # models batch: the paper's 6S and this fit, each at its own capacity
    both = jax.tree.map(lambda *x: jnp.stack(x), paper_pack_model(6), m)
    caps = jnp.array([40000.0, 40000.0])
    out = jax.vmap(lambda mm, cc: mm.outside_data(cc))(both, caps)
    np.testing.assert_array_equal(out, [True, True])
    out = jax.vmap(lambda mm, cc: mm.past_turning_point(cc))(both, jnp.array([6e4, 6e4]))
    np.testing.assert_array_equal(out, [False, True])


def test_turning_point_inside_the_data_is_warned_and_refused(tmp_path):
    from stagedrone_jax.components.pack import pack_model_problem

    p = tmp_path / "peaks.csv"  # a = -1e-8: the mass peaks at 3e-4 / 2e-8 = 15000 mAh
    _write_synthetic(p, {5: (-1e-8, 3e-4, 0.1)}, np.random.default_rng(3))
    fit = fit_catalogue(p)
    assert any(
        w.startswith("5S: fitted mass is not increasing")
        and "peaking at 15000 mAh" in w
        and "refused" in w
        for w in fit.warnings
    ), fit.warnings
    assert "peaks at C* = -b / (2 a) = 15000 mAh" in pack_model_problem(fit[5])


def test_json_keeps_range_and_chemistry_and_old_files_load_with_a_notice(tmp_path):
    fit = fit_catalogue(ISSUE18_CATALOGUE)
    li = energy_density_pack_model(200.0, cells=4, chemistry="Li-ion")
    path = save_models({**fit, 4: li}, tmp_path / "m.json")
    doc = json.loads(path.read_text())
    assert doc["models"]["6"]["capacity_range_mAh"] == [1800.0, 22000.0]
    assert doc["models"]["6"]["turning_point_mAh"] == pytest.approx(49900.0, abs=50.0)
    assert doc["models"]["4"]["turning_point_mAh"] is None
    back = load_models(path)
    assert np.asarray(back[6].capacity_range_mAh).tolist() == [1800.0, 22000.0]
    assert back[6].chemistry == "LiPo" and back[4].chemistry == "Li-ion"
    # a file from before the range was stored: range unknown, with a notice naming the file
    del doc["models"]["6"]["capacity_range_mAh"]
    del doc["models"]["6"]["chemistry"]
    old = tmp_path / "old.json"
    old.write_text(json.dumps(doc))
    with pytest.warns(UserWarning, match=r"old\.json: model '6': no capacity_range_mAh"):
        back = load_models(old)
    assert np.asarray(back[6].capacity_range_mAh).tolist() == [0.0, math.inf]
    assert not bool(back[6].outside_data(1e5)) and back[6].chemistry == "LiPo"
    assert bool(back[6].past_turning_point(1e5))  # the turning point is still caught
    doc["models"]["6"]["chemistry"] = "NiCd"
    old.write_text(json.dumps(doc))
    with pytest.warns(UserWarning), pytest.raises(ValueError, match="chemistry = 'NiCd'"):
        load_models(old)


def test_absurd_catalogue_values_are_refused_not_hung(tmp_path):
    """Issue 17: a catalogue capacity of 1e200 mAh overflowed the fit and hung LAPACK."""
    from stagedrone_jax.analyses.pack_fit import Catalogue, fit_packs

    p = tmp_path / "big.csv"
    p.write_text("cells,capacity_mAh,mass_g\n6,1800,291\n6,4000,636\n6,1e200,700\n6,22000,2650\n")
    with pytest.raises(CatalogueError, match=r"big\.csv:4: column 'capacity_mAh': capacity 1e200"):
        fit_battery_command(p, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    p.write_text("cells,capacity_mAh,mass_kg\n6,1800,0.291\n6,4000,2e6\n")
    with pytest.raises(CatalogueError, match=r"big\.csv:3: column 'mass_kg': mass 2e6"):
        read_catalogue(p)
    # a Catalogue built by hand skips the reader: the fit names the file and line itself
    cat = Catalogue(
        path="hand.csv",
        cells=np.array([6, 6, 6, 6]),
        capacity_mAh=np.array([1800.0, 4000.0, 1e200, 22000.0]),
        mass_kg=np.array([0.29, 0.64, 0.7, 2.65]),
        lines=np.array([2, 3, 7, 9]),
    )
    with pytest.raises(ValueError, match=r"hand\.csv:7: capacity 1e\+200 mAh"):
        fit_packs(cat)
