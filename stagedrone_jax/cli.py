"""``stagedrone`` command line: rotor, sweep, reproduce, fit-battery, init.

Errors in user input (config, arguments, data files) print one message and exit with code 2;
``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import itertools
import pathlib
import sys

EXIT_USAGE = 2


class UserError(Exception):
    """A problem with the user's input: printed without a traceback, exit code 2."""


def _enable_x64():
    import jax

    jax.config.update("jax_enable_x64", True)


def _prepare_out(out: pathlib.Path, force: bool, names: list[str]) -> None:
    existing = [n for n in names if (out / n).exists()]
    if existing and not force:
        raise UserError(
            f"{out}: already holds {', '.join(existing)}; use --force to overwrite "
            "(nothing was written)"
        )
    out.mkdir(parents=True, exist_ok=True)


def _floats(text: str, what: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what}: expected numbers separated by commas") from None
    return vals


def cmd_rotor(args) -> int:
    _enable_x64()
    import jax
    import jax.numpy as jnp

    from .bemt import BemtOptions, hover, hover_at_thrust
    from .builders import build_polar, build_rotor
    from .config import load_config
    from .polar_io import load_polar
    from .rotor import rotor_from_uiuc_file

    if args.config:
        cfg = load_config(args.config)
        rotor = build_rotor(cfg)
        polar = build_polar(cfg)
        opts = BemtOptions(cfg.rotor.tip_loss, cfg.rotor.hub_loss, cfg.rotor.swirl)
    else:
        if not (args.geometry and args.radius_m):
            raise UserError("rotor: give CONFIG, or --geometry FILE with --radius-m")
        if not args.radius_m > 0:
            raise UserError(f"--radius-m = {args.radius_m}: must be > 0")
        try:
            rotor = rotor_from_uiuc_file(
                args.geometry, radius_m=args.radius_m, n_blades=args.blades
            )
            polar = load_polar(args.polar)
        except ValueError as exc:
            raise UserError(str(exc)) from None
        opts = BemtOptions()
    rpms = args.rpm or []
    thrusts = args.thrust_N or []
    collectives = args.collective_deg or [0.0]
    if not rpms and not thrusts:
        raise UserError("rotor: give --rpm and/or --thrust-N operating points")
    for v in rpms + thrusts:
        if not v > 0:
            raise UserError(f"operating point {v}: RPM and thrust must be > 0")
    at_rpm = jax.jit(lambda r, n: hover(r, polar, n, options=opts))
    at_thrust = jax.jit(lambda r, t: hover_at_thrust(r, polar, t, options=opts))
    points = []
    for coll, (kind, value) in itertools.product(
        collectives, [("rpm", v) for v in rpms] + [("thrust", v) for v in thrusts]
    ):
        r = rotor.with_collective(coll)
        perf = at_rpm(r, jnp.asarray(value)) if kind == "rpm" else at_thrust(r, value)
        points.append(
            {
                "collective_deg": coll,
                "rpm": float(perf.rpm),
                "thrust_N": float(perf.thrust_N),
                "torque_Nm": float(perf.torque_Nm),
                "power_W": float(perf.power_W),
                "CT": float(perf.C_T),
                "CP": float(perf.C_P),
                "CT_prop": float(perf.CT_prop),
                "CP_prop": float(perf.CP_prop),
                "FM": float(perf.FM),
                "status": int(perf.status),
            }
        )
    head = (
        f"{'coll_deg':>8} {'rpm':>9} {'thrust_N':>10} {'torque_Nm':>10} {'power_W':>10} "
        f"{'C_T':>9} {'C_P':>10} {'CT_prop':>8} {'CP_prop':>8} {'FM':>6}"
    )
    print(f"rotor: R = {float(rotor.radius_m):.4f} m, sigma = {float(rotor.solidity):.4f}")
    print(head)
    for p in points:
        print(
            f"{p['collective_deg']:>8.2f} {p['rpm']:>9.1f} {p['thrust_N']:>10.4f} "
            f"{p['torque_Nm']:>10.5f} {p['power_W']:>10.3f} {p['CT']:>9.6f} {p['CP']:>10.7f} "
            f"{p['CT_prop']:>8.5f} {p['CP_prop']:>8.5f} {p['FM']:>6.3f}"
            + ("" if p["status"] == 0 else f"  status {p['status']}")
        )
    if args.json:
        from .results import atomic_write_text, dumps_json

        atomic_write_text(args.json, dumps_json({"points": points}))
        print(f"wrote {args.json}")
    return 0


def cmd_sweep(args) -> int:
    _enable_x64()
    from .config import load_config
    from .results import run_case, summary_table, write_sweep_outputs

    cfg = load_config(args.config)
    out = pathlib.Path(args.out)
    _prepare_out(out, args.force, ["sweep.json", "sweep.csv"])
    print(f"evaluating {cfg.case.name}: I = 1..{cfg.mission.max_stages} in one compiled pass ...")
    doc = run_case(cfg)
    print(summary_table(doc))
    for p in write_sweep_outputs(doc, out):
        print(f"wrote {p}")
    return 0


def cmd_reproduce(args) -> int:
    _enable_x64()
    from .reproduce import reproduce

    out = pathlib.Path(args.out)
    _prepare_out(out, args.force, ["REPRODUCTION.md"])
    path = reproduce(out, progress=not args.no_progress)
    print(f"wrote {path}")
    return 0


def cmd_fit_battery(args) -> int:
    _enable_x64()
    from .battery import CatalogueError, fit_battery_command, format_fit_table

    out = pathlib.Path(args.out)
    _prepare_out(out, args.force, ["battery_models.json"])
    try:
        summary = fit_battery_command(args.catalogue, out)
    except (CatalogueError, OSError) as exc:
        raise UserError(str(exc)) from None
    print(format_fit_table(summary))
    print(f"wrote {summary['models_json']}\nwrote {summary['plot_png']}")
    return 0


def cmd_init(args) -> int:
    from .config import write_starter_config

    try:
        path = write_starter_config(args.path, force=args.force)
    except FileExistsError:
        raise UserError(f"{args.path}: exists; use --force to overwrite") from None
    print(f"wrote {path} (a commented starter config; edit it, then `stagedrone sweep {path}`)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="stagedrone",
        description="Design multirotor UAVs that drop battery packs in flight (Kim & Son 2025): "
        "hover BEMT + pack mass models + the staging recursion, batched in JAX.",
    )
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    r = sub.add_parser("rotor", help="hover performance of one rotor (table, optional JSON)")
    r.add_argument("config", nargs="?", help="TOML config; its [rotor] section is used")
    r.add_argument("--geometry", help="UIUC blade geometry file (r/R c/R beta[deg])")
    r.add_argument("--radius-m", type=float, help="tip radius [m] (with --geometry)")
    r.add_argument("--blades", type=int, default=2, help="blade count (with --geometry)")
    r.add_argument(
        "--polar", default="naca0012", help="builtin polar name, polar file or XFOIL directory"
    )
    r.add_argument("--rpm", type=lambda s: _floats(s, "--rpm"), help="RPMs, e.g. 3000,4000")
    r.add_argument(
        "--thrust-N", type=lambda s: _floats(s, "--thrust-N"), help="thrusts [N] (RPM solved)"
    )
    r.add_argument(
        "--collective-deg",
        type=lambda s: _floats(s, "--collective-deg"),
        help="collective pitch changes [deg] added to the blade",
    )
    r.add_argument("--json", help="write the points to this JSON file")
    r.set_defaults(func=cmd_rotor)

    s = sub.add_parser("sweep", help="all stage counts of one case: table, JSON, CSV, figures")
    s.add_argument("config", help="TOML config (see `stagedrone init`)")
    s.add_argument("--out", required=True, help="output folder (sweep.json, sweep.csv, PNGs)")
    s.add_argument("--force", action="store_true", help="overwrite existing outputs")
    s.set_defaults(func=cmd_sweep)

    rp = sub.add_parser("reproduce", help="every paper case -> REPRODUCTION.md (no arguments)")
    rp.add_argument("--out", default="reproduction", help="output folder [default: reproduction]")
    rp.add_argument("--force", action="store_true", help="overwrite existing outputs")
    rp.add_argument("--no-progress", action="store_true", help="no progress bar")
    rp.set_defaults(func=cmd_reproduce)

    fb = sub.add_parser("fit-battery", help="fit pack mass vs capacity per cell count")
    fb.add_argument(
        "catalogue", help="CSV catalogue (droneapp ';' format or cells,capacity_mAh,mass_g)"
    )
    fb.add_argument("--out", required=True, help="folder for battery_models.json and the plot")
    fb.add_argument("--force", action="store_true", help="overwrite existing outputs")
    fb.set_defaults(func=cmd_fit_battery)

    i = sub.add_parser("init", help="write a commented starter config")
    i.add_argument("path", nargs="?", default="stagedrone.toml", help="[default: stagedrone.toml]")
    i.add_argument("--force", action="store_true", help="overwrite an existing file")
    i.set_defaults(func=cmd_init)
    return p


def main(argv=None) -> int:
    from .config import ConfigError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, UserError) as exc:
        if args.debug:
            raise
        print(f"stagedrone: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("stagedrone: interrupted (outputs already written are complete)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
