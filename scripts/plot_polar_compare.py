"""Plot the default NACA 0012 polar (NeuralFoil table) against the packaged XFOIL polars.

Writes docs/img/polar_compare.png and prints the comparison table used in docs/polars.md.
Uses only the packaged data (no NeuralFoil needed)::

    python scripts/plot_polar_compare.py [--out docs/img/polar_compare.png]
"""

from __future__ import annotations

import argparse
import pathlib

import jax
import jax.numpy as jnp
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from stagedrone_jax.io.polar_files import DATA_DIR, default_polar, load_polar, read_xfoil_polar  # noqa: E402

jax.config.update("jax_enable_x64", True)

REPO = pathlib.Path(__file__).resolve().parents[1]
CASES = [(1e5, "0.100"), (3e5, "0.300"), (1e6, "1.000")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=REPO / "docs/img/polar_compare.png")
    args = parser.parse_args()
    nf = default_polar()
    xf = load_polar("naca0012_xfoil")
    look_nf = jax.vmap(nf, in_axes=(0, None))

    print(
        "| Re | cl(4 deg) NeuralFoil | cl(4 deg) XFOIL | cd(0 deg) NeuralFoil | cd(0 deg) XFOIL |"
    )
    print("|---|---|---|---|---|")
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    a_near = np.linspace(-20.0, 20.0, 401)
    for (re, tag), color in zip(CASES, ["C0", "C1", "C2"], strict=True):
        _, a, cl, cd = read_xfoil_polar(
            DATA_DIR / "xfoil_naca0012_ncrit6" / f"naca0012_re{tag}e6.txt"
        )
        cl_nf, cd_nf = (np.asarray(x) for x in look_nf(jnp.deg2rad(a_near), re))
        cl4 = float(nf(np.deg2rad(4.0), re)[0])
        cd0 = float(nf(0.0, re)[1])
        print(
            f"| {re:.0e} | {cl4:.3f} | {cl[a == 4.0][0]:.3f} | {cd0:.5f} | {cd[a == 0.0][0]:.5f} |"
        )
        lbl = f"Re {re:.0e}"
        axes[0].plot(a_near, cl_nf, color=color, label=f"NeuralFoil {lbl}")
        axes[0].plot(a, cl, "o", ms=2.5, color=color, label=f"XFOIL {lbl}")
        axes[1].plot(a_near, cd_nf, color=color)
        axes[1].plot(a, cd, "o", ms=2.5, color=color)
    a_full = np.linspace(-180.0, 180.0, 1441)
    for p, ls, name in [(nf, "-", "NeuralFoil+Viterna"), (xf, "--", "XFOIL+Viterna")]:
        cl_f, cd_f = (
            np.asarray(x) for x in jax.vmap(p, in_axes=(0, None))(jnp.deg2rad(a_full), 1e6)
        )
        axes[2].plot(a_full, cl_f, "k" + ls, lw=1, label=f"cl {name}")
        axes[2].plot(a_full, cd_f, "r" + ls, lw=1, label=f"cd {name}")
    axes[0].set(xlabel="alpha [deg]", ylabel="cl", title="NACA 0012 lift")
    axes[1].set(xlabel="alpha [deg]", ylabel="cd", title="drag", ylim=(0, 0.2))
    axes[2].set(xlabel="alpha [deg]", ylabel="cl, cd", title="full circle, Re 1e6")
    axes[0].legend(fontsize=7)
    axes[2].legend(fontsize=7)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(
        "default polar (NeuralFoil xlarge, n_crit 9) vs XFOIL/xflr5 (n_crit 6, qprop.c); "
        "post-stall: Viterna-Corrigan"
    )
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
