"""``stagedrone`` command line: rotor, sweep, reproduce, fit-battery, init.

Errors in user input (config, arguments, data files) print one message and exit with code 2;
``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import itertools
import math
import os
import pathlib
import shlex
import signal
import sys

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


class UserError(Exception):
    """A problem with the user's input: printed without a traceback, exit code 2."""


def _setup_jax(args) -> None:
    """Float64 everywhere, and the persistent compilation cache unless ``--no-cache``.

    A Ctrl-C during the imports is held back until they are done (cut in the middle, jaxlib's
    initialisation can abort the process instead of raising)."""
    from stagedrone_jax.io.writer import deferred_interrupts

    with deferred_interrupts():
        import jax

        jax.config.update("jax_enable_x64", True)
        if not args.no_cache:
            from stagedrone_jax.io.compile_cache import enable_compilation_cache

            enable_compilation_cache()


@contextlib.contextmanager
def _locked_out(out: pathlib.Path, command: str):
    """Hold the lock on the output folder ``out`` for the run (another run into it exits 2
    naming it), after removing the temporary files an interrupted run left there (io.writer)."""
    from stagedrone_jax.io.writer import OutputLock

    with OutputLock(out, command) as lock:
        if lock.warning:
            print(f"stagedrone: warning: {lock.warning}", file=sys.stderr)
        for path in lock.removed_temps:
            print(f"removed {path} (a temporary file left by an interrupted run)", file=sys.stderr)
        yield lock


def _interrupted(exc: BaseException) -> bool:
    """A Ctrl-C, or an error it caused: a SIGINT that lands in a C extension's import (e.g.
    matplotlib's, on the first figure) comes back as ``ImportError: initialization failed``, with
    the handler's flag set."""
    from stagedrone_jax.io.writer import interrupt_requested

    return isinstance(exc, KeyboardInterrupt) or (
        isinstance(exc, Exception) and interrupt_requested()
    )


def _resume_command(args, command: str, out: pathlib.Path, *, resume: bool = True) -> str:
    """The exact command that continues this run: the same options, plus ``--resume``; with
    ``resume=False`` the command as it was given (``--resume`` / ``--force`` as they were)."""
    parts = ["stagedrone", *(["--no-cache"] if args.no_cache else []), command]
    if command == "optimize":
        parts.append(str(args.config))
    parts += ["--out", str(out)]
    if resume or args.resume:
        parts.append("--resume")
    elif args.force:
        parts.append("--force")
    if command == "reproduce":
        if args.max_stages is not None:
            parts += ["--max-stages", str(args.max_stages)]
        parts += [
            flag for flag, on in (("--full", args.full), ("--cases-only", args.cases_only)) if on
        ]
    if args.no_progress:
        parts.append("--no-progress")
    return shlex.join(parts)


def _interrupted_before_start(args, command: str, out: pathlib.Path) -> int:
    """A Ctrl-C before the run wrote anything (imports, the config, the output checks): the
    command as it was given is what continues it (``--resume`` would find no checkpoint)."""
    print(
        "stagedrone: interrupted before this run wrote anything; continue with: "
        f"{_resume_command(args, command, out, resume=False)}",
        file=sys.stderr,
    )
    return EXIT_INTERRUPTED


def _interrupted_when_complete(out: pathlib.Path) -> int:
    """A Ctrl-C after the run returned (releasing the folder, printing the summary): every
    output is written, there is nothing to continue."""
    print(
        f"stagedrone: interrupted after the run was complete (every output in {out} is "
        "written; nothing to continue)",
        file=sys.stderr,
    )
    return EXIT_INTERRUPTED


def _prepare_out(out: pathlib.Path, force: bool, names: list[str]) -> None:
    """Refuse an output folder that would lose something: every file the command writes counts
    (figures too). The folder itself is created only when the first output is written, so a run
    that fails before that leaves nothing behind."""
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a folder (nothing was written)")
    # the manifest counts too: a run replaces it, and the one there may be a user's file or
    # another command's (its output set would lose its record)
    from stagedrone_jax.io.writer import MANIFEST_NAME

    existing = [n for n in [*names, MANIFEST_NAME] if os.path.lexists(out / n)]
    if existing and not force:
        raise UserError(
            f"{out}: already holds {', '.join(existing)}; use --force to overwrite "
            "(nothing was written)"
        )


def _check_memory(cfg, command: str, **sizes) -> None:
    """Refuse, before anything is created, a run whose estimated peak memory exceeds what is
    available (app/memory_estimate.py): exit 2 naming the size that drives it."""
    from stagedrone_jax.app.memory_estimate import MemoryEstimateError, estimate_memory

    try:
        estimate_memory(cfg, command, **sizes)
    except MemoryEstimateError as exc:
        raise UserError(str(exc)) from None


def _floats(text: str, what: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what}: expected numbers separated by commas") from None
    return vals


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {value}")
    return value


def _fields(module) -> tuple:
    """A module's fields, in its own leaf order (the compiled program stays the same)."""
    import dataclasses

    return tuple(getattr(module, f.name) for f in dataclasses.fields(module))


def _rotor_at_rpm(polar, options, rotor, rpm, atmosphere):
    from stagedrone_jax.aero.bemt import hover

    return _fields(hover(rotor, polar, rpm, atmosphere, options=options, check=False))


def _rotor_at_thrust(polar, options, rotor, thrust_N, atmosphere):
    from stagedrone_jax.aero.bemt import hover_at_thrust

    perf = hover_at_thrust(rotor, polar, thrust_N, atmosphere, options=options, check=False)
    return _fields(perf)


def _default_airfoil() -> str:
    """``rotor.airfoil``'s default (the config schema is its one source)."""
    import dataclasses

    from stagedrone_jax.io.config.case_sections import RotorConfig

    return next(f.default for f in dataclasses.fields(RotorConfig) if f.name == "airfoil")


def cmd_rotor(args) -> int:
    if args.json:  # before any work: refuse what would be lost
        from stagedrone_jax.io.writer import check_replaceable

        target = check_replaceable(args.json)
        if target.exists() and not args.force:
            raise UserError(f"{target}: exists; use --force to overwrite (nothing was written)")
    _setup_jax(args)
    import dataclasses
    import warnings

    import jax.numpy as jnp

    from stagedrone_jax.aero.bemt import NOTICE_TEXT, BemtOptions, RotorStatus
    from stagedrone_jax.components.atmosphere import Atmosphere
    from stagedrone_jax.io.builders import bemt_options, build_polar, build_rotor
    from stagedrone_jax.io.config import load_config
    from stagedrone_jax.io.geometry_files import rotor_from_geometry_file
    from stagedrone_jax.io.polar_files import PolarExtendedWarning, load_polar

    if args.stations is not None and not 4 <= args.stations <= 256:
        raise UserError(f"--stations = {args.stations}: allowed 4..256")
    air = {
        "density_kg_m3": args.density_kg_m3,
        "viscosity_Pa_s": args.viscosity_Pa_s,
        "speed_of_sound_m_s": args.speed_of_sound_m_s,
    }
    from stagedrone_jax.io.config.document import BY_SECTION

    for name, v in air.items():  # the [atmosphere] keys' own ranges (one source of truth)
        f = BY_SECTION["atmosphere"][name]
        if v is not None and not (math.isfinite(v) and f.in_range(v)):
            raise UserError(f"--{name.replace('_', '-')} = {v}: allowed {f.allowed_text()}")
    if args.polar_re is not None and not (math.isfinite(args.polar_re) and args.polar_re > 0):
        raise UserError(f"--polar-re = {args.polar_re}: must be finite and > 0")
    # a polar file's notices (a partial alpha range extended) are printed as notices, once
    with warnings.catch_warnings(record=True) as polar_notices:
        warnings.simplefilter("always", PolarExtendedWarning)
        if args.config:
            cfg = load_config(args.config)
            if args.stations is not None:
                cfg = dataclasses.replace(
                    cfg, rotor=dataclasses.replace(cfg.rotor, n_stations=args.stations)
                )
            rotor = build_rotor(cfg)
            polar = build_polar(cfg)
            opts = bemt_options(cfg)
            # the config's [atmosphere]
            base_air = {k: float(getattr(cfg.atmosphere, k)) for k in air}
        else:
            if not args.geometry:
                raise UserError(
                    "rotor: give CONFIG, or --geometry FILE (with --radius-m for a table in r/R)"
                )
            if args.radius_m is not None and not (
                math.isfinite(args.radius_m) and args.radius_m > 0
            ):
                raise UserError(f"--radius-m = {args.radius_m}: must be finite and > 0")
            try:
                rotor = rotor_from_geometry_file(
                    args.geometry,
                    radius_m=args.radius_m,
                    n_blades=args.blades,
                    n_stations=24 if args.stations is None else args.stations,
                )
                polar = load_polar(
                    _default_airfoil() if args.polar is None else args.polar, re=args.polar_re
                )
            except ValueError as exc:
                raise UserError(str(exc)) from None
            opts = BemtOptions()  # the rotor model's defaults (the paper's)
            base_air = {k: float(getattr(Atmosphere(), k)) for k in air}  # ISA sea level
    extended = [w for w in polar_notices if issubclass(w.category, PolarExtendedWarning)]
    for w in extended[:3]:
        print(f"notice: {w.message}", file=sys.stderr)
    if len(extended) > 3:
        print(f"notice: ... and {len(extended) - 3} more polar tables extended", file=sys.stderr)
    for w in polar_notices:
        if not issubclass(w.category, PolarExtendedWarning):
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    given = {  # an option on the command line wins over the config
        k: getattr(args, k)
        for k in ("hub_loss", "swirl", "root", "compressibility", "stall_delay")
        if getattr(args, k) is not None
    }
    opts = dataclasses.replace(opts, **given)
    air = {k: base_air[k] if v is None else v for k, v in air.items()}
    atm = Atmosphere(**{k: jnp.asarray(v, float) for k, v in air.items()})
    sound_m_s = air["speed_of_sound_m_s"]
    rpms = args.rpm or []
    thrusts = args.thrust_N or []
    collectives = args.collective_deg or [0.0]
    if not rpms and not thrusts:
        raise UserError("rotor: give --rpm and/or --thrust-N operating points")
    for v in rpms + thrusts:
        if not (math.isfinite(v) and v > 0):
            raise UserError(f"operating point {v}: RPM and thrust must be finite and > 0")
    for c in collectives:
        if not (math.isfinite(c) and abs(c) <= 90.0):
            raise UserError(f"--collective-deg {c}: must be finite, within -90..90 deg")
    # hover at tip Mach >= 1 is outside the model (incompressible blade elements, subsonic polars)
    radius_m = float(rotor.radius_m)
    rpm_limit = sound_m_s / radius_m * 60.0 / (2.0 * math.pi)  # tip Mach 1
    mach_rule = (
        f"R = {radius_m:g} m, speed of sound {sound_m_s:g} m/s; allowed: tip Mach "
        f"= rpm * 2 pi / 60 * R / speed of sound < 1, i.e. rpm < {rpm_limit:.0f}"
    )
    for v in rpms:
        if not v < rpm_limit:
            raise UserError(
                f"--rpm {v:g}: tip speed {v * 2.0 * math.pi / 60.0 * radius_m:.4g} m/s is tip "
                f"Mach {v / rpm_limit:.4g} ({mach_rule})"
            )
    # inputs checked above: the compiled programs carry no run-time checks (cache-friendly)
    from stagedrone_jax.aero.bemt import RotorPerformance
    from stagedrone_jax.io import program_cache

    # the polar and the options are constants of the programs, as in a jit of a closure
    def at_rpm(r, n, a):
        out = program_cache.call("rotor_at_rpm", _rotor_at_rpm, (r, n, a), {}, (polar, opts))
        return RotorPerformance(*out)

    def at_thrust(r, t, a):
        out = program_cache.call("rotor_at_thrust", _rotor_at_thrust, (r, t, a), {}, (polar, opts))
        return RotorPerformance(*out)

    points = []
    for coll, (kind, value) in itertools.product(
        collectives, [("rpm", v) for v in rpms] + [("thrust", v) for v in thrusts]
    ):
        r = rotor.with_collective(coll)
        perf = at_rpm(r, jnp.asarray(value), atm) if kind == "rpm" else at_thrust(r, value, atm)
        if kind == "thrust" and not float(perf.rpm) < rpm_limit:
            t_max = float(at_rpm(r, jnp.asarray(rpm_limit), atm).thrust_N)
            raise UserError(
                f"--thrust-N {value:g}: needs {float(perf.rpm):.4g} rpm, tip Mach "
                f"{float(perf.rpm) / rpm_limit:.4g} ({mach_rule}); at collective {coll:g} deg "
                f"this rotor makes about {t_max:.4g} N at tip Mach 1"
            )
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
            # RotorStatus notice bits (Re / alpha outside the polar's data), only when set
            | ({"notices": int(perf.notices)} if int(perf.notices) else {})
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
            + ("" if not p.get("notices") else f"  notice {p['notices']}")
        )
    notices = 0
    for p in points:
        notices |= p.get("notices", 0)
    lo_re, hi_re = polar.re_range
    where = {  # the polar's own figures beside the shared text
        RotorStatus.RE_BELOW_TABLE: f"; the polar's lowest is {lo_re:.3g}",
        RotorStatus.RE_ABOVE_TABLE: f"; the polar's highest is {hi_re:.3g}",
        RotorStatus.ALPHA_OUTSIDE_DATA: " (e.g. Viterna)",
        RotorStatus.MACH_ABOVE_DRAG_RISE: ", where the incompressible polar does not hold",
    }
    for bit, text in NOTICE_TEXT.items():
        if notices & int(bit):
            print(
                f"notice {int(bit)} ({bit.name}): {text} at a blade station{where[bit]}",
                file=sys.stderr,
            )
    if args.json:
        from stagedrone_jax.io.serialize import dumps_json
        from stagedrone_jax.io.writer import atomic_write_text

        atomic_write_text(args.json, dumps_json({"points": points}))
        print(f"wrote {args.json}")
    return 0


def cmd_sweep(args) -> int:
    from stagedrone_jax.app.figure_worker import FigureWorker

    # matplotlib's import and the figures run in a second process, beside JAX's import here
    with FigureWorker() as figures:
        return _sweep(args, figures)


def _sweep(args, figures) -> int:
    _setup_jax(args)
    from stagedrone_jax.io.writer import deferred_interrupts

    with deferred_interrupts():
        from stagedrone_jax.app.case import run_case, summary_table, write_sweep_outputs
        from stagedrone_jax.io.config import load_config
        from stagedrone_jax.io.config.toml_out import config_sha256
        from stagedrone_jax.io.writer import raise_if_interrupted, remove_manifest, write_manifest

    if args.samples is not None and not 0 <= args.samples <= 100000:
        raise UserError(f"--samples = {args.samples}: allowed 0..100000")
    if args.seed is not None and not 0 <= args.seed < 2**31:
        raise UserError(f"--seed = {args.seed}: allowed 0..2147483647")
    cfg = load_config(args.config)
    _check_memory(cfg, "sweep", samples=args.samples)
    out = pathlib.Path(args.out)
    with _locked_out(out, "sweep"):
        _prepare_out(out, args.force, list(SWEEP_OUTPUTS))
        remove_manifest(out)  # the old set is being replaced: until the new manifest, no claim
        print(
            f"evaluating {_shown(cfg.case.name)}: I = 1..{cfg.mission.max_stages} in one "
            "compiled pass ..."
        )
        doc = run_case(cfg, samples=args.samples, seed=args.seed)
        raise_if_interrupted()
        print(summary_table(doc))
        written = write_sweep_outputs(doc, out, figures)
        for p in written:
            print(f"wrote {p}")
        for name in SWEEP_OUTPUTS:  # an output of an earlier run that this one does not make
            stale = out / name
            if stale not in written and stale.is_file():
                stale.unlink()
                print(f"removed {stale} (from an earlier run; this run does not make it)")
        raise_if_interrupted()
        config_hash = config_sha256(cfg, {"samples": args.samples, "seed": args.seed})
        write_manifest(out, "sweep", config_hash, written)
        print(f"wrote {out / 'manifest.json'}")
    return 0


def _shown(name: str, limit: int = 80) -> str:
    """A name as printed in one line: control characters escaped, long names shortened."""
    text = name.encode("unicode_escape").decode("ascii") if not name.isprintable() else name
    return text if len(text) <= limit else f"{text[: limit - 20]}... ({len(name)} characters)"


#: every file `stagedrone sweep` may write (the Monte Carlo figure only with --samples)
SWEEP_OUTPUTS = (
    "sweep.json",
    "sweep.csv",
    "power_vs_time.png",
    "battery_mass_vs_stages.png",
    "uncertainty_bands.png",
)


def _resumable(args, command: str, run):
    """Run a resumable command's ``run(args, out, complete, started)`` and say how a Ctrl-C
    ended it: (exit code, None) when one did, (None, the run's result) otherwise.

    ``run`` appends to ``started`` when its run begins (from there its own handler prints the
    ``--resume`` command and it returns None) and, once its outputs are written, enters a
    deferral of Ctrl-C on ``complete``, which is left only after the folder is released. So a
    Ctrl-C before the run prints the command as given, and one after it says the run is
    complete."""
    out = pathlib.Path(args.out)
    started: list[bool] = []
    try:
        with contextlib.ExitStack() as complete:
            result = run(args, out, complete, started)
    except BaseException as exc:
        if not _interrupted(exc):
            raise
        if started:  # the run had returned: the Ctrl-C came as it released the folder
            return _interrupted_when_complete(out), None
        return _interrupted_before_start(args, command, out), None
    if result is None:  # interrupted in the run: the resume command is printed
        return EXIT_INTERRUPTED, None
    from stagedrone_jax.io.writer import interrupt_requested

    if interrupt_requested():
        return _interrupted_when_complete(out), None
    return None, result


def cmd_reproduce(args) -> int:
    code, path = _resumable(args, "reproduce", _reproduce)
    if code is not None:
        return code
    print(f"wrote {path}")
    return 0


def _reproduce(args, out: pathlib.Path, complete: contextlib.ExitStack, started: list):
    """cmd_reproduce's run: the report's path, or None when a Ctrl-C in the run ended it (the
    resume command printed). Once the report is written, ``complete`` holds Ctrl-C back until
    the caller has released the folder and reported."""
    _setup_jax(args)
    from stagedrone_jax.io.writer import deferred_interrupts

    with deferred_interrupts():
        from stagedrone_jax.app.reproduce import (
            CASES,
            CHECKPOINT,
            DEFAULT_SECTIONS,
            EXTRA_SECTIONS,
            REPORT,
            STANDARD_SECTIONS,
            reproduce,
            standard_sections,
        )

    if args.resume and args.force:
        raise UserError("--resume and --force exclude each other (resume keeps what is there)")
    if args.resume and not (out / CHECKPOINT).is_file():  # before the lock makes a folder
        raise UserError(f"{out / CHECKPOINT}: no checkpoint to resume from; run without --resume")
    with _locked_out(out, "reproduce"):
        if args.resume:
            if not (out / CHECKPOINT).is_file():
                raise UserError(
                    f"{out / CHECKPOINT}: no checkpoint to resume from; run without --resume"
                )
        else:
            try:
                _prepare_out(out, args.force, [REPORT, CHECKPOINT, *CASES])
            except UserError as exc:
                if (out / CHECKPOINT).is_file():
                    raise UserError(
                        f"{exc}; or continue an interrupted run with --resume"
                    ) from None
                raise
        try:
            started.append(True)
            names = list(STANDARD_SECTIONS) if args.full else list(DEFAULT_SECTIONS)
            if args.cases_only:
                names = []
            sections = standard_sections(names, args.max_stages) + list(EXTRA_SECTIONS)
            path = reproduce(
                out,
                progress=not args.no_progress,
                resume=args.resume,
                max_stages=args.max_stages,
                extra_sections=sections,
            )
        except BaseException as exc:
            if not _interrupted(exc):
                raise
            print(
                f"stagedrone: interrupted; finished cases and {out / CHECKPOINT} are saved; "
                f"continue with: {_resume_command(args, 'reproduce', out)}",
                file=sys.stderr,
            )
            return None
        complete.enter_context(deferred_interrupts(raise_after=False))
    return path


def cmd_fit_battery(args) -> int:
    _setup_jax(args)
    from stagedrone_jax.io.writer import deferred_interrupts

    with deferred_interrupts():
        from stagedrone_jax.app.fit_battery import fit_battery_command, format_fit_table
        from stagedrone_jax.io.pack_files import CatalogueError
        from stagedrone_jax.io.writer import file_sha256, remove_manifest, write_manifest

    out = pathlib.Path(args.out)
    try:  # the manifest's config hash: the catalogue's bytes (read before any output)
        catalogue_hash = file_sha256(args.catalogue)
    except OSError as exc:
        raise UserError(f"{args.catalogue}: cannot read the catalogue ({exc.strerror})") from None
    with _locked_out(out, "fit-battery"):
        _prepare_out(out, args.force, ["battery_models.json", "battery_fit.png"])
        remove_manifest(out)
        try:
            summary = fit_battery_command(args.catalogue, out)
        except (CatalogueError, OSError) as exc:
            raise UserError(str(exc)) from None
        print(format_fit_table(summary))
        print(f"wrote {summary['models_json']}\nwrote {summary['plot_png']}")
        write_manifest(
            out, "fit-battery", catalogue_hash, [summary["models_json"], summary["plot_png"]]
        )
        print(f"wrote {out / 'manifest.json'}")
    return 0


def cmd_init(args) -> int:
    from stagedrone_jax.io.config import write_starter_config

    try:
        path = write_starter_config(args.path, force=args.force, minimal=args.minimal)
    except FileExistsError:
        raise UserError(f"{args.path}: exists; use --force to overwrite") from None
    kind = "a minimal" if args.minimal else "a commented"
    print(
        f"wrote {path} ({kind} starter config, realistic losses on; edit it, then "
        f"`stagedrone sweep {path} --out out`)"
    )
    return 0


def cmd_optimize(args) -> int:
    code, result = _resumable(args, "optimize", _optimize)
    if code is not None:
        return code
    out = pathlib.Path(args.out)
    doc, output_names, before = result
    key = doc["objective"]
    for label in ("baseline", "free_allocation", "optimized", "grid_best"):
        if label in doc:
            e = doc[label]
            print(f"{label:>16}: stages {e.get('stages')}, {key} {e.get(key)}")
    print(f"optimizer at least as good as the grid: {doc['optimizer_beats_grid']}")
    for name in output_names:
        if (out / name).exists():
            verb = "kept" if _stamp(out / name) == before[name] else "wrote"
            print(f"{verb} {out / name}")
    return 0


def _optimize(args, out: pathlib.Path, complete: contextlib.ExitStack, started: list):
    """cmd_optimize's run: (document, output names, their stamps before), or None when a
    Ctrl-C in the run ended it (the resume command printed). Once the outputs are written,
    ``complete`` holds Ctrl-C back until the caller has released the folder and reported."""
    _setup_jax(args)
    from stagedrone_jax.io.writer import deferred_interrupts

    with deferred_interrupts():
        from stagedrone_jax.app.optimize import (
            CHECKPOINT_NAME,
            OUTPUT_NAMES,
            CheckpointError,
            run_optimize,
        )
        from stagedrone_jax.io.config import load_config

    cfg = load_config(args.config)
    if args.resume and args.force:
        raise UserError("--resume and --force exclude each other (--force starts over)")
    if cfg.rotor.geometry_file:
        raise UserError(
            f"{args.config}: rotor.geometry_file is set; `optimize` designs parametric "
            "rotors only (give radius_m, solidity, twist_deg, pitch)"
        )
    # a resumed run too: with no checkpoint, or one saved before the grid search ended, it runs
    # the grid search the estimate counts (and a run the estimate let start may resume)
    _check_memory(cfg, "optimize")
    with _locked_out(out, "optimize"):
        if args.force:
            (out / CHECKPOINT_NAME).unlink(missing_ok=True)
        elif not args.resume:
            _prepare_out(out, False, [*OUTPUT_NAMES, CHECKPOINT_NAME])
        try:
            started.append(True)
            before = {n: _stamp(out / n) for n in OUTPUT_NAMES}
            doc = run_optimize(cfg, out, resume=args.resume, progress=not args.no_progress)
        except CheckpointError as exc:
            raise UserError(str(exc)) from None
        except BaseException as exc:
            if not _interrupted(exc):
                raise
            saved = (
                f"{out / CHECKPOINT_NAME} is saved"
                if (out / CHECKPOINT_NAME).is_file()
                else "no checkpoint yet (interrupted in the grid search)"
            )
            print(
                f"stagedrone: interrupted; {saved}; continue with: "
                f"{_resume_command(args, 'optimize', out)}",
                file=sys.stderr,
            )
            return None
        complete.enter_context(deferred_interrupts(raise_after=False))
    return doc, OUTPUT_NAMES, before


def _stamp(path: pathlib.Path):
    """(inode, mtime) of a file, None when absent: tells a rewritten output from a kept one."""
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_ino, st.st_mtime_ns)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="stagedrone",
        description="Design multirotor UAVs that drop battery packs in flight (Kim & Son 2025): "
        "hover BEMT + pack mass models + the staging recursion, batched in JAX.",
        epilog="Units are in the option names (_m metres, _N newtons, _deg degrees, rpm rev/min) "
        "and in the config keys (docs/config_reference.md). Exit codes: 0 done (infeasible "
        "designs are results, not errors), 2 bad input (config, arguments, data files: one "
        "message naming the file, key or line), 130 interrupted. "
        "Start with `stagedrone init` then `stagedrone sweep stagedrone.toml --out out`.",
    )
    from importlib.metadata import PackageNotFoundError, version

    try:  # one source: the version in pyproject.toml, as installed
        dist_version = version("stagedrone_jax")
    except PackageNotFoundError:  # a source tree that was never installed
        dist_version = "0+unknown"
    p.add_argument(
        "--version", action="version", version=f"stagedrone {dist_version}", help="show the version"
    )
    p.add_argument("--debug", action="store_true", help="show the Python traceback on input errors")
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="do not use the persistent compilation cache for this run (default folder "
        "~/.cache/stagedrone_jax/jax; move it with STAGEDRONE_CACHE_DIR=DIR, switch it off "
        "with STAGEDRONE_CACHE_DIR=off)",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    r = sub.add_parser(
        "rotor",
        help="hover performance of one rotor (table, optional JSON)",
        description="Hover BEMT for one rotor at given RPMs and/or thrusts: thrust [N], torque "
        "[N m], shaft power [W], C_T, C_P (rotor and propeller conventions) and figure of merit. "
        "Give a CONFIG (its [rotor] and [atmosphere] sections) or --geometry with --radius-m.",
    )
    r.add_argument(
        "config", nargs="?", help="TOML case config; its [rotor] section is used (optional)"
    )
    r.add_argument(
        "--geometry",
        metavar="FILE",
        help="blade geometry file: APC PE0 (*-PERF.PE0), a table with named columns "
        "(r/R or r_m / r_mm / r_in, c/R or chord_m / chord_mm / chord_in, beta_deg or "
        "twist_deg, ...) or UIUC r/R c/R beta numbers",
    )
    r.add_argument(
        "--radius-m",
        type=float,
        metavar="R",
        help="tip radius [m] (with --geometry: required for a table in r/R; a PE0 file or a "
        "table in a length unit states its own, which this must match)",
    )
    r.add_argument(
        "--blades",
        type=_positive_int,
        default=None,
        help="blade count [-], a whole number >= 1 (with --geometry) [default: the file's "
        "BLADES: line (APC PE0), else 2]",
    )
    r.add_argument(
        "--polar",
        default=None,
        help="airfoil polar (with --geometry): builtin name, a polar file (XFOIL/xflr5, "
        "AeroDyn, CCBlade, CSV with an Alpha,Cl,Cd header or the project's re,alpha_deg,cl,cd) "
        "or a directory of one-Re files forming one (alpha, Re) table; partial alpha ranges "
        f"are extended (Viterna) with a notice [default: {_default_airfoil()}, as rotor.airfoil]",
    )
    r.add_argument(
        "--polar-re",
        type=float,
        metavar="RE",
        help="Reynolds number of an Alpha,Cl,Cd CSV --polar file [default: from the file's "
        "'Reynolds number,' line or its name, e.g. naca2412_re100000.csv]",
    )
    r.add_argument(
        "--rpm",
        type=lambda s: _floats(s, "--rpm"),
        metavar="LIST",
        help="rotor speeds [rev/min], comma separated, e.g. 3000,4000",
    )
    r.add_argument(
        "--thrust-N",
        type=lambda s: _floats(s, "--thrust-N"),
        metavar="LIST",
        help="thrusts per rotor [N], comma separated; the RPM is solved for each",
    )
    r.add_argument(
        "--collective-deg",
        type=lambda s: _floats(s, "--collective-deg"),
        metavar="LIST",
        help="collective pitch changes [deg] added to every blade station, comma separated "
        "[default: 0]",
    )
    r.add_argument(
        "--stations",
        type=_positive_int,
        metavar="N",
        help="blade-element stations, 4..256 [default: the config's rotor.n_stations, or 24]",
    )
    r.add_argument(
        "--swirl",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="include swirl (angular induction) [default: the config's rotor.swirl, or off]",
    )
    r.add_argument(
        "--hub-loss",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="Prandtl hub loss [default: the config's rotor.hub_loss, or off]",
    )
    r.add_argument(
        "--root",
        choices=("bracket", "outermost", "blend"),
        default=None,
        help="inflow root where a station at an abrupt stall edge has several: the one the "
        "search reaches (bracket, the paper cases'), the attached-flow one (outermost), or a "
        "blend continuous in pitch and rpm (blend; docs/validation.md 6) [default: the config's "
        "rotor.root, or bracket]",
    )
    r.add_argument(
        "--compressibility",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="Prandtl-Glauert lift correction below the drag-rise Mach [default: the config's "
        "rotor.compressibility and rotor.mach_drag_rise, or off and 0.7]",
    )
    r.add_argument(
        "--stall-delay",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="Snel rotational stall delay of the section lift [default: the config's "
        "rotor.stall_delay, or off]",
    )
    for flag, dest, unit, what in (
        ("--density-kg-m3", "density_kg_m3", "kg/m^3", "air density"),
        ("--viscosity-Pa-s", "viscosity_Pa_s", "Pa s", "air dynamic viscosity"),
        ("--speed-of-sound-m-s", "speed_of_sound_m_s", "m/s", "speed of sound (tip Mach limit)"),
    ):
        r.add_argument(
            flag,
            dest=dest,
            type=float,
            metavar="X",
            help=f"{what} [{unit}] [default: the config's [atmosphere], or ISA sea level]",
        )
    r.add_argument("--json", metavar="OUT", help="also write the points to this JSON file")
    r.add_argument("--force", action="store_true", help="overwrite the --json file if it exists")
    r.set_defaults(func=cmd_rotor)

    s = sub.add_parser(
        "sweep",
        help="all stage counts of one case: table, JSON, CSV, figures",
        description="Evaluate stage counts I = 1..mission.max_stages of one case in one "
        "compiled pass: total battery mass [kg] and endurance [min] per I, feasibility with its "
        "reason, the best I, required power [W] vs time [min]. Infeasible designs are reported, "
        "not errors.",
    )
    s.add_argument("config", help="TOML case config (see `stagedrone init`)")
    s.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="output folder for sweep.json, sweep.csv, power_vs_time.png, "
        "battery_mass_vs_stages.png and manifest.json (written last: every output's SHA-256 "
        "and the config's hash); one run at a time per folder",
    )
    s.add_argument("--force", action="store_true", help="overwrite outputs already in --out")
    s.add_argument(
        "--samples",
        type=int,
        metavar="N",
        help="Monte Carlo samples [-] (motor efficiency, pack mass residuals, airfoil drag; "
        "overrides uncertainty.samples; 0 = none): adds distributions per stage count to "
        "sweep.json / sweep.csv and uncertainty_bands.png",
    )
    s.add_argument(
        "--seed", type=int, metavar="S", help="Monte Carlo seed (overrides uncertainty.seed)"
    )
    s.set_defaults(func=cmd_sweep)

    rp = sub.add_parser(
        "reproduce",
        help="every paper case -> REPRODUCTION.md (no arguments)",
        description="Run every case of Kim & Son (2025) from the embedded configs and write "
        "DIR/REPRODUCTION.md (the paper's numbers beside ours, with the gap) and per-case "
        "outputs. A checkpoint (DIR/checkpoint.json) and a manifest of the outputs "
        "(DIR/manifest.json: SHA-256 and config hash of each) are kept after each case: after "
        "Ctrl-C, --resume runs only the cases not yet done, and again any case whose outputs "
        "the manifest does not vouch for.",
    )
    rp.add_argument(
        "--out",
        default="reproduction",
        metavar="DIR",
        help="output folder [default: reproduction]",
    )
    rp.add_argument("--force", action="store_true", help="overwrite outputs already in --out")
    rp.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted run in --out from its checkpoint.json",
    )
    rp.add_argument(
        "--max-stages",
        type=_positive_int,
        metavar="N",
        help="cap the stage sweep at N stages [-] for a quick look (the report then covers "
        "I = 1..N only) [default: each config's mission.max_stages]",
    )
    rp.add_argument(
        "--full",
        action="store_true",
        help="add the Monte Carlo / sensitivity, co-design and calibration sections to the report "
        "(about 20 min more; the default report has the paper cases and the realistic-losses "
        "section, about 1 min)",
    )
    rp.add_argument(
        "--cases-only",
        action="store_true",
        help="only the paper cases: no extra report sections (fastest)",
    )
    rp.add_argument("--no-progress", action="store_true", help="no progress bar")
    rp.set_defaults(func=cmd_reproduce)

    fb = sub.add_parser(
        "fit-battery",
        help="fit pack mass vs capacity per cell count",
        description="Fit the paper's quadratic pack model W [kg] = a C^2 + b C + c (C in mAh) "
        "per cell count to a catalogue; prints R^2 and the residual std [kg]; writes "
        "battery_models.json (use it as battery.model in a config) and a Fig 5-style plot.",
    )
    fb.add_argument(
        "catalogue",
        help="CSV catalogue: droneapp ';' format, or columns cells [-], capacity_mAh [mAh], "
        "mass_g [g]",
    )
    fb.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="folder for battery_models.json and the plot",
    )
    fb.add_argument("--force", action="store_true", help="overwrite outputs already in --out")
    fb.set_defaults(func=cmd_fit_battery)

    i = sub.add_parser(
        "init",
        help="write a commented starter config",
        description="Write a starter case config (a 7 kg quadrotor, with the realistic loss "
        "and hardware set on: docs/realistic_losses.md) in which every key is documented with "
        "its type, unit, allowed range and default; --minimal writes only the keys it sets.",
    )
    i.add_argument(
        "path",
        nargs="?",
        default="stagedrone.toml",
        help="file to write [default: stagedrone.toml]",
    )
    i.add_argument("--force", action="store_true", help="overwrite an existing file")
    i.add_argument(
        "--minimal",
        action="store_true",
        help="a short config: only the keys the starter sets, one line each with its unit",
    )
    i.set_defaults(func=cmd_init)

    op = sub.add_parser(
        "optimize",
        help="co-design propeller and per-stage allocation for every stage count (gradients)",
        description="Gradient-based co-design (augmented Lagrangian with Adam inside, exact "
        "gradients): propeller radius, solidity, twist, pitch and the per-stage allocation, for "
        "every stage count at once, with constraints (frame radius, tip Mach, stall, motor "
        "limits, pack range) and a grid search as proof; a design variable that ends at a box "
        "bound is named on stderr. Settings in the config's [optimize] section. Writes "
        "optimize.json, optimized.toml (a config `stagedrone sweep` accepts, re-running "
        "feasibly) and convergence.png.",
    )
    op.add_argument("config", help="TOML config (parametric rotor)")
    op.add_argument("--out", required=True, help="output folder")
    op.add_argument("--resume", action="store_true", help="continue from the checkpoint in --out")
    op.add_argument("--force", action="store_true", help="start over, overwriting --out")
    op.add_argument("--no-progress", action="store_true", help="no progress bar")
    op.set_defaults(func=cmd_optimize)
    return p


def _data_file_errors() -> tuple[type[Exception], ...]:
    """Errors of the data-file readers; each message names the file (and line where known)."""
    from stagedrone_jax.app.reproduce import ReproduceError
    from stagedrone_jax.io.geometry_files import GeometryFileError
    from stagedrone_jax.io.motor_tables import MotorTableError
    from stagedrone_jax.io.pack_files import CatalogueError
    from stagedrone_jax.io.polar_files import PolarFileError
    from stagedrone_jax.io.writer import OutputError

    return (
        PolarFileError,
        GeometryFileError,
        MotorTableError,
        CatalogueError,
        ReproduceError,
        OutputError,
    )


def main(argv=None, *, exiting: bool = False) -> int:
    """Run one command; returns the exit code (0 done, 2 bad input, 130 interrupted).

    ``exiting``: the process ends right after (:func:`run`), so a Ctrl-C from the end of the
    command on is ignored; put back to Python's default handler instead, it would raise a
    KeyboardInterrupt nobody catches and kill the process by SIGINT (exit -2) after a complete
    run.

    Ctrl-C is handled from the first line (io.writer.install_interrupt_handler): whatever it
    lands in (imports, a JAX callback that would swallow it) the run ends with exit code 130 and
    one line, never a traceback and never exit 0."""
    from stagedrone_jax.io.writer import install_interrupt_handler, interrupt_requested

    restore = install_interrupt_handler()
    try:
        code = _main(argv)
    except KeyboardInterrupt:  # in the parser or the message printing itself
        code = EXIT_INTERRUPTED
        print("stagedrone: interrupted", file=sys.stderr)
    finally:
        restore(signal.SIG_IGN if exiting else None)
    if interrupt_requested() and code != EXIT_INTERRUPTED:  # swallowed on its way up
        print("stagedrone: interrupted (outputs already written are complete)", file=sys.stderr)
        code = EXIT_INTERRUPTED
    return code


def run() -> None:
    """The process's entry point (the ``stagedrone`` script, ``python -m stagedrone_jax``):
    :func:`main`, then a quick exit with its code.

    After a sweep, Python's own shutdown (freeing every JAX and XLA object one at a time) takes
    longer than loading the compiled sweep: 0.6 s of a 5.5 s warm run here. Nothing of the
    command depends on it: every output is written and closed by then, the ``atexit`` handlers
    still run (JAX's, logging's, pending ``weakref.finalize`` clean-ups) and the standard
    streams are flushed; only the freeing of memory the operating system takes back anyway is
    skipped. A Ctrl-C from here on is ignored: the outputs are complete and the code is set."""
    code = main(exiting=True)
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe (| head), a closed stream
            pass
    os._exit(code or 0)


def _main(argv) -> int:
    from stagedrone_jax.io.config import ConfigError

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # bad arguments (argparse printed usage + error) or --help
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    try:
        return args.func(args)
    except (ConfigError, UserError) as exc:
        if args.debug:
            raise
        print(f"stagedrone: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:  # before the clause below, which imports the readers
        print("stagedrone: interrupted (outputs already written are complete)", file=sys.stderr)
        return EXIT_INTERRUPTED
    except _data_file_errors() as exc:  # malformed polar/geometry/motor/catalogue: file + line
        if args.debug:
            raise
        print(f"stagedrone: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except Exception as exc:  # last resort: one clear line, the traceback only with --debug
        if args.debug:
            raise
        print(
            f"stagedrone: error: {type(exc).__name__}: {exc} (outputs already written are "
            "complete; run with --debug for the traceback, and please report it)",
            file=sys.stderr,
        )
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
