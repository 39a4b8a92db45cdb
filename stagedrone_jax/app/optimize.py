"""``stagedrone optimize``: run the co-design of a config, checkpointed, and write
``optimize.json``, ``optimized.toml`` (a config ``stagedrone sweep`` accepts) and
``convergence.png``."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import pathlib
import sys
import tempfile

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from stagedrone_jax.analyses.codesign import (
    ACTIVE_TOL,
    CONSTRAINT_NAMES,
    FEASIBILITY_TOL,
    STAGE_CONSTRAINTS,
    CodesignProblem,
    CodesignResult,
    OptimizerSettings,
    OptState,
    best_lane,
    best_per_stage_count,
    evaluate_lanes_and_parts,
    grid_search,
    initial_state,
    n_multipliers,
    optimize,
)
from stagedrone_jax.app.plots import new_figure
from stagedrone_jax.io import program_cache
from stagedrone_jax.io.config import config_to_toml
from stagedrone_jax.io.config.toml_out import config_sha256
from stagedrone_jax.io.problem_builders import problem_from_config
from stagedrone_jax.io.serialize import dumps_json
from stagedrone_jax.io.writer import (
    MANIFEST_NAME,
    atomic_write,
    atomic_write_text,
    deferred_interrupts,
    raise_if_interrupted,
    read_manifest,
    remove_manifest,
    save_figure,
    verify_output,
    write_manifest,
)
from stagedrone_jax.numerics.units import G0
from stagedrone_jax.system.staging import reason_text


def natural_objective(problem: CodesignProblem, value) -> float:
    """A normalised objective as total pack mass [kg] (target) or endurance [min]."""
    value = float(value)
    if not math.isfinite(value):
        return math.nan
    s = float(problem.objective_scale)
    return value * s if problem.mode == "target" else -value * s * 60.0


def _num(x, digits=7):
    x = float(x)
    return float(f"{x:.{digits}g}") if math.isfinite(x) else None


def entry_dict(problem: CodesignProblem, ev_i, design_vec, n_stages: int) -> dict:
    """One evaluated design as a JSON-able dict (standard types; non-finite -> None)."""
    n = int(n_stages)
    g = np.asarray(ev_i.g)
    names = problem.design_names
    bounds = {}
    for k, name in enumerate(names):
        lo, hi = float(problem.lower[k]), float(problem.upper[k])
        v = float(design_vec[k])
        tol = 1e-6 * (hi - lo)
        bounds[name] = "upper" if v >= hi - tol else "lower" if v <= lo + tol else None
    limits = dict(zip(CONSTRAINT_NAMES, np.asarray(ev_i.limits).tolist(), strict=True))
    cap = np.asarray(ev_i.capacity_mAh)[:n]
    values = {
        "radius": float(design_vec[0]),
        "tip_mach": float(ev_i.tip_mach),
        "blade_loading": float(ev_i.ct_over_sigma),
        "motor_current": float(ev_i.current_A),
        "motor_power": float(ev_i.power_W),
        "motor_thrust": float(ev_i.thrust_N),
        "pack_capacity_min": float(cap.min()),
        "pack_capacity_max": float(cap.max()),
        "battery_budget": float(ev_i.total_battery_mass_kg),
    }
    constraints = {
        name: {
            "value": _num(values[name]),
            "limit": _num(limits[name]),
            "g": _num(g[k]),
            "active": bool(g[k] >= -ACTIVE_TOL),
            "violated": bool(g[k] > FEASIBILITY_TOL),
        }
        for k, name in enumerate(CONSTRAINT_NAMES)
    }
    status = int(ev_i.status)
    out = {
        "stages": n,
        "total_battery_mass_kg": _num(ev_i.total_battery_mass_kg),
        "endurance_min": _num(float(ev_i.endurance_h) * 60.0),
        "feasible": bool(ev_i.feasible),
        "status_reason": reason_text(status) or None,
        "design": {k: _num(design_vec[i]) for i, k in enumerate(names)},
        "design_at_bound": bounds,
        "durations_min": [_num(x * 60.0, 12) for x in np.asarray(ev_i.durations_h)[:n]],
        "pack_mass_kg": [_num(x) for x in np.asarray(ev_i.pack_mass_kg)[:n]],
        "capacity_mAh": [_num(x) for x in cap],
        "constraints": constraints,
        "active_constraints": [k for k, c in constraints.items() if c["active"]],
    }
    if problem.sizing == "closure" or problem.parts is not None:
        w1 = float(ev_i.takeoff_mass_kg)
        t_full = float(ev_i.full_throttle_thrust_N)
        n_rot = float(problem.models.vehicle.n_rotors)
        tw = n_rot * t_full / (w1 * G0) if math.isfinite(t_full) and w1 > 0 else None
        out.update(
            takeoff_mass_kg=_num(w1),
            dry_mass_kg=_num(ev_i.dry_mass_kg),
            sizing_mass_kg=_num(ev_i.sizing_mass_kg),
            thrust_to_weight_full_throttle=_num(tw) if tw is not None else None,
        )
    return out


def _index(evs, i):
    return jax.tree_util.tree_map(lambda a: np.asarray(a)[i], evs)


def parts_dict(sized_i) -> dict:
    """The parts sized for one design (scaled parts) as a JSON-able dict."""
    m = sized_i.motor
    return {
        "motors_kg": _num(sized_i.motors_kg),
        "escs_kg": _num(sized_i.escs_kg),
        "blades_kg": _num(sized_i.blades_kg),
        "frame_kg": _num(sized_i.frame_kg),
        "parts_kg": _num(sized_i.parts_kg),
        "motor_kv_rpm_per_V": _num(m.circuit.kv_rpm_per_V),
        "motor_resistance_ohm": _num(m.circuit.resistance_ohm),
        "motor_max_torque_Nm": _num(m.max_torque_Nm),
        "full_throttle_rpm": _num(sized_i.rpm_max),
        "arm_length_m": _num(sized_i.arm_length_m),
        "all_laws_in_range": bool(sized_i.all_in_range),
        "laws_out_of_range": sized_i.laws_out_of_range(),
    }


def phase_entries(problem: CodesignProblem, design_vecs, logits, n_stages):
    """Evaluate I_max lanes (one per stage count) and return (per-I dicts, best index or -1)."""
    evs, sized = evaluate_lanes_and_parts(
        problem, jnp.asarray(design_vecs), jnp.asarray(logits), n_stages
    )
    out = [
        entry_dict(problem, _index(evs, i), np.asarray(design_vecs)[i], int(n_stages[i]))
        for i in range(len(n_stages))
    ]
    if sized is not None:
        for i, e in enumerate(out):
            e["parts"] = parts_dict(_index(sized, i))
    feas = np.asarray(evs.feasible)
    obj = np.where(feas, np.asarray(evs.objective), np.nan)
    if not feas.any():
        return out, -1
    j = int(np.nanargmin(obj) if problem.mode == "target" else np.nanargmax(obj))
    return out, j


def per_stage_best(problem: CodesignProblem, result: CodesignResult):
    """(design vectors (I_max, 4), logits (I_max, I_max)) of the best lane per stage count; a
    stage count with no feasible lane keeps the lane's starting point (reported infeasible)."""
    idx = best_per_stage_count(result, problem.max_stages)
    lanes_of = np.asarray(result.n_lane)
    dv, zz = [], []
    for k, j in enumerate(idx):
        jj = j if j >= 0 else int(np.nonzero(lanes_of == k + 1)[0][0])
        dv.append(np.asarray(result.best_design)[jj])
        zz.append(np.asarray(result.best_logits)[jj] if j >= 0 else np.zeros(problem.max_stages))
    return np.asarray(dv), np.asarray(zz)


def optimized_config(cfg, design_vec, durations_min, note: str = ""):
    """``cfg`` with the optimised propeller and the allocation as ``mission.durations_min``
    (target mode: `stagedrone sweep` evaluates exactly that allocation); a fifth design entry
    (closure with scaled parts) is the maximum take-off mass the parts are sized for,
    ``vehicle.takeoff_mass_kg``."""
    rotor = dataclasses.replace(
        cfg.rotor,
        radius_m=float(design_vec[0]),
        solidity=float(design_vec[1]),
        twist_deg=float(design_vec[2]),
        pitch_075_deg=float(design_vec[3]),
        root_pitch_deg=None,
    )
    n = len(durations_min)
    mission = dataclasses.replace(
        cfg.mission,
        mode="target",
        target_endurance_min=None,
        durations_min=tuple(float(x) for x in durations_min),
        max_stages=max(cfg.mission.max_stages, n),
    )
    case = dataclasses.replace(
        cfg.case,
        name=f"{cfg.case.name}_optimized",
        description=(
            f"{cfg.case.description} -- co-designed by stagedrone optimize. {note}"
        ).strip(),
    )
    vehicle, optimize_cfg = cfg.vehicle, cfg.optimize
    if len(design_vec) > 4:
        w_size = float(design_vec[4])
        vehicle = dataclasses.replace(vehicle, takeoff_mass_kg=w_size)
        w_lo = optimize_cfg.min_takeoff_mass_kg
        if w_lo is not None and not w_lo < w_size:  # at its lower bound: a valid config again
            optimize_cfg = dataclasses.replace(optimize_cfg, min_takeoff_mass_kg=None)
    return dataclasses.replace(
        cfg, rotor=rotor, mission=mission, case=case, vehicle=vehicle, optimize=optimize_cfg
    )


CHECKPOINT_NAME = "optimize_checkpoint.npz"
OUTPUT_NAMES = ("optimize.json", "optimized.toml", "convergence.png")


class CheckpointError(ValueError):
    """A checkpoint that cannot be resumed (another config, or unreadable)."""


def _fingerprint(cfg) -> str:
    text = config_to_toml(cfg).split("\n", 1)[1]  # without the header naming the source file
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _save_checkpoint(path, data: dict) -> None:
    with deferred_interrupts():  # a Ctrl-C here is raised once the checkpoint is on disk
        atomic_write(path, lambda fh: np.savez(fh, **data))


def _load_checkpoint(path, fingerprint: str) -> dict:
    if not path.exists():
        return {}
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except Exception as exc:  # truncated (BadZipFile, EOFError), not an archive, pickled data
        raise CheckpointError(
            f"{path}: cannot read the checkpoint ({type(exc).__name__}: {exc}); use --force to "
            "start over"
        ) from None
    if str(data.get("fingerprint")) != fingerprint:
        raise CheckpointError(
            f"{path}: the checkpoint is of another config or [optimize] settings; "
            "use --force to start over"
        )
    return data


def _check_arrays(path, data: dict, problem: CodesignProblem, settings, phases) -> None:
    """Raise :class:`CheckpointError` when an array the resume needs is missing, not numeric or
    of the wrong shape (a damaged or hand-edited checkpoint), before any of it is used."""
    n = problem.max_stages

    def bad(key, why):
        return CheckpointError(
            f"{path}: damaged checkpoint: {key} {why}; use --force to start over"
        )

    def need(key, shape, kind="fiub"):
        if key not in data:
            raise bad(key, "is missing")
        a = data[key]
        if a.dtype.kind not in kind:
            raise bad(key, f"has type {a.dtype}, expected numbers")
        if shape is not None and a.shape != shape:
            raise bad(key, f"has shape {a.shape}, expected {shape}")
        return a

    if "grid_objective" in data:
        for key, shape in (
            ("grid_objective", ()),
            ("grid_design", (len(problem.design_names),)),
            ("grid_n_stages", ()),
            ("grid_fractions", (n,)),
            ("grid_n_evaluations", ()),
            ("grid_n_power_curves", ()),
        ):
            need(key, shape)
    for name, fixed in phases:
        if f"{name}_done" in data:
            lanes = need(f"{name}_n_lane", None, "iu")
            if lanes.ndim != 1 or lanes.size == 0 or lanes.min() < 1 or lanes.max() > n:
                raise bad(f"{name}_n_lane", f"is not a list of stage counts 1..{n}")
            m = lanes.shape[0]
            need(f"{name}_done", (), "b")
            need(f"{name}_best_obj", (m,))
            need(f"{name}_best_design", (m, len(problem.design_names)))
            need(f"{name}_best_logits", (m, n))
            need(f"{name}_n_evaluations", (), "iu")
            need(f"{name}_multipliers", (m, n_multipliers(problem)))
            need(f"{name}_penalty", (m,))
            steps = need(f"{name}_hist_obj", None).shape
            if len(steps) != 2 or steps[1] != m:
                raise bad(f"{name}_hist_obj", f"has shape {steps}, expected (steps, {m})")
            need(f"{name}_hist_viol", steps)
        elif f"{name}_leaf0" in data:
            template, _ = initial_state(problem, settings, fixed)
            leaves = jax.tree_util.tree_leaves(template)
            for i, leaf in enumerate(leaves):
                need(f"{name}_leaf{i}", tuple(np.shape(leaf)))
            m = np.shape(leaves[-1])[0] if np.ndim(leaves[-1]) else None
            for key in (f"{name}_hist_obj", f"{name}_hist_viol"):
                shape = need(key, None).shape
                if len(shape) != 2 or (m is not None and shape[1] != m):
                    raise bad(key, f"has shape {shape}, expected (steps, lanes)")


def _state_leaves(state: OptState, prefix: str) -> dict:
    leaves = jax.tree_util.tree_leaves(state)
    return {f"{prefix}_leaf{i}": np.asarray(x) for i, x in enumerate(leaves)}


def _restore_state(problem, settings, fixed_design, data, prefix):
    template, _ = initial_state(problem, settings, fixed_design)
    leaves, treedef = jax.tree_util.tree_flatten(template)
    restored = [jnp.asarray(data[f"{prefix}_leaf{i}"]) for i in range(len(leaves))]
    hist = (
        [np.asarray(data[f"{prefix}_hist_obj"])],
        [np.asarray(data[f"{prefix}_hist_viol"])],
    )
    return jax.tree_util.tree_unflatten(treedef, restored), hist


def _verified_outputs(out_dir: pathlib.Path, config_hash: str) -> tuple[list[str], dict]:
    """(outputs present in ``out_dir``, {output: why it is not trusted}) against the manifest."""
    manifest = read_manifest(out_dir)
    present = [n for n in OUTPUT_NAMES if os.path.lexists(out_dir / n)]
    untrusted = {}
    for name in present:
        reason = verify_output(out_dir, manifest, name, config_hash)
        if reason:
            untrusted[name] = reason
    if manifest is not None and not untrusted:  # a listed output that is gone
        for name in manifest["files"]:
            if name in OUTPUT_NAMES and name not in present:
                untrusted[name] = "it is missing"
    return present, untrusted


def run_optimize(cfg, out_dir, *, resume: bool = False, progress: bool = True) -> dict:
    """`stagedrone optimize`: grid search, allocation-only and full co-design, with an atomic
    checkpoint every ``optimize.checkpoint_every`` steps; writes ``optimize.json``,
    ``optimized.toml`` and ``convergence.png`` to ``out_dir``, then ``manifest.json`` listing
    them with their SHA-256 and the config's hash. Returns the JSON document.

    With ``resume``, outputs already in ``out_dir`` are trusted only when the manifest lists
    them with matching hashes for this config: with a finished checkpoint and trusted outputs
    nothing is redone; otherwise the outputs are rebuilt from the checkpoint (and a line says
    why). Without a checkpoint, outputs that are not trusted are never overwritten: that raises
    :class:`CheckpointError` (use ``--force``)."""
    out_dir = pathlib.Path(out_dir)
    o = cfg.optimize
    config_hash = config_sha256(cfg)
    ckpt = out_dir / CHECKPOINT_NAME
    untrusted: dict = {}
    if resume:
        present, untrusted = _verified_outputs(out_dir, config_hash)
        if not ckpt.exists() and present:
            if untrusted:
                why = "; ".join(f"{n}: {r}" for n, r in untrusted.items())
                raise CheckpointError(
                    f"{out_dir}: no {CHECKPOINT_NAME} to resume from, and the outputs there are "
                    f"not verified outputs of this config ({why}); nothing was written; use "
                    "--force to start over"
                )
            if "optimize.json" in present:
                print(
                    f"{out_dir}: outputs complete and verified by {MANIFEST_NAME}; nothing to do",
                    file=sys.stderr,
                )
                return json.loads((out_dir / "optimize.json").read_text(encoding="utf-8"))
    else:
        remove_manifest(out_dir)
    problem = problem_from_config(cfg)
    settings = OptimizerSettings(
        n_starts=o.n_starts,
        n_steps=o.n_steps,
        learning_rate=o.learning_rate,
        seed=o.seed,
        chunk=o.checkpoint_every,
    )
    fp = _fingerprint(cfg)
    data = _load_checkpoint(ckpt, fp) if resume else {}
    phases = ([("allocation", True)] if o.compare_allocation else []) + [("codesign", False)]
    _check_arrays(ckpt, data, problem, settings, phases)
    finished = all(f"{name}_done" in data for name, _ in phases) and "grid_objective" in data
    if resume and finished and not untrusted and (out_dir / "optimize.json").is_file():
        print(
            f"{out_dir}: the checkpoint is finished and the outputs are verified by "
            f"{MANIFEST_NAME}; nothing to do",
            file=sys.stderr,
        )
        return json.loads((out_dir / "optimize.json").read_text(encoding="utf-8"))
    for name, reason in untrusted.items():
        print(f"{out_dir / name}: not trusted ({reason}); rebuilding it", file=sys.stderr)
    data["fingerprint"] = np.asarray(fp)

    if "grid_objective" not in data:
        if progress:
            print(
                f"grid search: {o.grid_points}^{len(problem.design_names)} designs x stage "
                "counts x allocations ..."
            )
        grid = grid_search(
            problem,
            o.grid_points,
            alloc_resolution=o.grid_alloc_resolution,
            runner=program_cache.call,
        )
        data.update(
            grid_objective=np.asarray(grid["objective"]),
            grid_design=np.asarray(
                grid["design"]
                if grid["design"] is not None
                else np.full(len(problem.design_names), np.nan)
            ),
            grid_n_stages=np.asarray(grid["n_stages"] or 0),
            grid_fractions=np.asarray(
                grid["fractions"] if grid["fractions"] is not None else np.zeros(problem.max_stages)
            ),
            grid_n_evaluations=np.asarray(grid["n_evaluations"]),
            grid_n_power_curves=np.asarray(grid["n_power_curves"]),
        )
        _save_checkpoint(ckpt, data)
        raise_if_interrupted()

    results = {}
    bar = tqdm(
        total=settings.n_steps * len(phases), desc="optimize", unit="step", disable=not progress
    )
    try:
        for name, fixed in phases:
            if f"{name}_done" in data:
                bar.update(settings.n_steps)
                results[name] = _result_from(data, name, fixed)
                continue
            state = history = None
            if f"{name}_leaf0" in data:
                state, history = _restore_state(problem, settings, fixed, data, name)
                bar.update(int(state.step))
            last = [int(state.step) if state is not None else 0]

            def callback(st, hist, name=name, last=last):
                step = int(st.step)
                bar.update(step - last[0])
                last[0] = step
                obj = np.asarray(hist[0][-1][-1])
                viol = np.asarray(hist[1][-1][-1])
                j = int(np.argmin(obj))
                bar.set_postfix_str(
                    f"{name} objective {natural_objective(problem, obj[j]):.4g} "
                    f"violation {float(viol[j]):.2e}"
                )
                data.update(_state_leaves(st, name))
                data[f"{name}_hist_obj"] = np.concatenate(hist[0])
                data[f"{name}_hist_viol"] = np.concatenate(hist[1])
                _save_checkpoint(ckpt, data)
                raise_if_interrupted()  # a Ctrl-C a callback swallowed: stop here, saved

            res = optimize(
                problem,
                settings,
                fixed_design=fixed,
                state=state,
                history=history,
                callback=callback,
                runner=program_cache.call,
            )
            data.update(
                {
                    f"{name}_done": np.asarray(True),
                    f"{name}_best_obj": np.asarray(res.best_obj),
                    f"{name}_best_design": np.asarray(res.best_design),
                    f"{name}_best_logits": np.asarray(res.best_logits),
                    f"{name}_n_lane": np.asarray(res.n_lane),
                    f"{name}_hist_obj": np.asarray(res.history_obj),
                    f"{name}_hist_viol": np.asarray(res.history_violation),
                    f"{name}_n_evaluations": np.asarray(res.n_evaluations),
                    f"{name}_multipliers": np.asarray(res.multipliers),
                    f"{name}_penalty": np.asarray(res.penalty),
                }
            )
            _save_checkpoint(ckpt, data)
            results[name] = res
            raise_if_interrupted()
    finally:
        bar.close()

    doc = build_document(cfg, problem, data, results)
    best = doc["optimized"]
    if best["feasible"]:
        design_exact, durations_exact = exact_best(problem, results["codesign"], best["stages"])
        toml_cfg = optimized_config(
            cfg,
            design_exact,
            durations_exact,
            note=(
                f"Optimised {doc['objective']}: {best[doc['objective']]} "
                f"(baseline {doc['baseline'][doc['objective']]}); see optimize.json."
            ),
        )
    remove_manifest(out_dir)  # the outputs are being replaced: no claim until the new manifest
    written = []
    if best["feasible"]:
        atomic_write_text(out_dir / "optimized.toml", config_to_toml(toml_cfg))
        written.append("optimized.toml")
    else:  # an optimized.toml of an earlier run would sit beside this run's optimize.json
        stale = out_dir / "optimized.toml"
        if stale.is_file() and not stale.is_symlink():
            stale.unlink()
            print(
                f"removed {stale} (from an earlier run; no feasible design this time)",
                file=sys.stderr,
            )
    atomic_write_text(out_dir / "optimize.json", dumps_json(doc))
    plot_convergence(problem, results, out_dir / "convergence.png", doc)
    written += ["optimize.json", "convergence.png"]
    write_manifest(out_dir, "optimize", config_hash, written)
    for line in doc["warnings"]:
        print(line, file=sys.stderr)
    return doc


def exact_best(problem: CodesignProblem, result: CodesignResult, n_stages: int):
    """(design vector, stage durations [min]) of the best lane with ``n_stages`` stages, at full
    precision: ``optimized.toml`` must hold the very design the optimiser found feasible (the
    JSON rounds the design to 7 digits: a rounded design is another design, which can cross a
    limit the optimum touches by far more than the 1e-9 feasibility tolerance)."""
    dv, zz = per_stage_best(problem, result)
    counts = jnp.arange(1, problem.max_stages + 1)
    # the program phase_entries runs, on its shapes: nothing more to compile
    evs, _ = evaluate_lanes_and_parts(problem, jnp.asarray(dv), jnp.asarray(zz), counts)
    k = int(n_stages) - 1
    durations = np.asarray(evs.durations_h)[k, : int(n_stages)] * 60.0
    return [float(x) for x in dv[k]], [float(x) for x in durations]


def _bound_key(cfg, name: str, which: str) -> str:
    """The config key that sets one bound of the design box (io.problem_builders)."""
    o = cfg.optimize
    if name == "radius_m":
        if which == "upper":
            return (
                "optimize.max_radius_m"
                if o.max_radius_m is not None
                else "rotor.radius_m (the frame limit; optimize.max_radius_m unset)"
            )
        return (
            "optimize.min_radius_m"
            if o.min_radius_m is not None
            else "optimize.min_radius_m (unset: half the radius upper bound)"
        )
    if name == "takeoff_mass_kg":
        if which == "upper":
            return "vehicle.takeoff_mass_kg (the maximum take-off mass)"
        return (
            "optimize.min_takeoff_mass_kg"
            if o.min_takeoff_mass_kg is not None
            else "optimize.min_takeoff_mass_kg (unset: vehicle.payload_kg + vehicle.other_kg)"
        )
    key = {"solidity": "solidity_range", "twist_deg": "twist_range_deg"}.get(
        name, "pitch_range_deg"
    )
    return f"optimize.{key}[{0 if which == 'lower' else 1}]"


def bound_warnings(cfg, doc: dict) -> list[str]:
    """One console line per design variable of the optimised design that ends at a box bound:
    its name, value, which bound and the config key that sets it (the optimum may lie outside
    the box, so the bound, not the physics, decides it)."""
    best = doc.get("optimized", {})
    lines = []
    for name, which in (best.get("design_at_bound") or {}).items():
        if which is None:
            continue
        lo, hi = doc["box"][name]
        lines.append(
            f"warning: optimized {name} = {best['design'][name]:.7g} is at its {which} bound "
            f"{hi if which == 'upper' else lo:.7g} (set by {_bound_key(cfg, name, which)}); the "
            "box, not a physical constraint, stops the optimiser there"
        )
    return lines


def _attach_multipliers(problem: CodesignProblem, entries: list, result: CodesignResult):
    """Add each constraint's augmented-Lagrangian multiplier (end of the run, best lane of each
    stage count) to the entries: the sum over stages of the per-stage multipliers, i.e. the fall
    of the normalised objective per unit relative relaxation of that limit at every stage (KKT
    sensitivity); None for the radius, a box bound kept by projection."""
    if result.multipliers is None:
        return
    idx = best_per_stage_count(result, problem.max_stages)
    lam = np.asarray(result.multipliers)
    n_s = len(STAGE_CONSTRAINTS)
    for entry, j in zip(entries, idx, strict=True):
        if j < 0:
            continue
        stage = lam[j, :-1].reshape(problem.max_stages, n_s).sum(0)
        values = {"radius": None, **dict(zip(STAGE_CONSTRAINTS, stage, strict=True))}
        values["battery_budget"] = lam[j, -1]
        for c, v in values.items():
            entry["constraints"][c]["multiplier"] = None if v is None else _num(v)


def _result_from(data, name, fixed) -> CodesignResult:
    return CodesignResult(
        n_lane=jnp.asarray(data[f"{name}_n_lane"]),
        best_obj=jnp.asarray(data[f"{name}_best_obj"]),
        best_design=jnp.asarray(data[f"{name}_best_design"]),
        best_logits=jnp.asarray(data[f"{name}_best_logits"]),
        history_obj=np.asarray(data[f"{name}_hist_obj"]),
        history_violation=np.asarray(data[f"{name}_hist_viol"]),
        n_evaluations=int(data[f"{name}_n_evaluations"]),
        fixed_design=fixed,
        multipliers=jnp.asarray(data[f"{name}_multipliers"]),
        penalty=jnp.asarray(data[f"{name}_penalty"]),
    )


def _pct(new, old, mode):
    if new is None or old is None or not old:
        return None
    gain = (old - new) / old if mode == "target" else (new - old) / old
    return _num(gain * 100.0, 5)


def build_document(cfg, problem: CodesignProblem, data: dict, results: dict) -> dict:
    """The ``optimize.json`` document from the grid and the optimiser results."""
    n = problem.max_stages
    counts = np.arange(1, n + 1)
    base = np.asarray(problem.baseline_vector())
    base_vec = np.broadcast_to(base, (n, len(base)))
    base_entries, bj = phase_entries(problem, base_vec, np.zeros((n, n)), counts)
    key = problem.objective_name
    doc = {
        "case": cfg.case.name,
        "mode": problem.mode,
        "sizing": problem.sizing,
        "parts": "scaled" if problem.parts is not None else "given",
        "objective": key,
        "sense": "minimise" if problem.mode == "target" else "maximise",
        "units": {"mass": "kg", "endurance": "min", "length": "m", "angle": "deg"},
        "target_endurance_min": _num(float(problem.target_h) * 60.0)
        if problem.mode == "target"
        else None,
        "stage_counts": counts.tolist(),
        "box": {
            k: [_num(problem.lower[i]), _num(problem.upper[i])]
            for i, k in enumerate(problem.design_names)
        },
        "constraint_names": list(CONSTRAINT_NAMES),
        "active_tolerance": ACTIVE_TOL,
    }
    doc["baseline"] = (
        base_entries[bj] if bj >= 0 else {"stages": None, key: None, "feasible": False}
    )
    doc["baseline"]["allocation"] = "uniform (paper eq 3)"
    per_i = {"baseline": base_entries}
    for name in ("allocation", "codesign"):
        if name not in results:
            continue
        dv, zz = per_stage_best(problem, results[name])
        entries, j = phase_entries(problem, dv, zz, counts)
        _attach_multipliers(problem, entries, results[name])
        per_i[name] = entries
        label = "free_allocation" if name == "allocation" else "optimized"
        doc[label] = entries[j] if j >= 0 else {"stages": None, key: None, "feasible": False}
        doc[label]["allocation"] = "free (softmax fractions of the endurance)"
    doc["per_stage_count"] = [
        {
            "stages": int(c),
            **{
                f"{ph}_{key}": (per_i[ph][i][key] if per_i[ph][i]["feasible"] else None)
                for ph in per_i
            },
        }
        for i, c in enumerate(counts)
    ]
    g_obj = float(data["grid_objective"])
    grid_nat = natural_objective(problem, g_obj) if math.isfinite(g_obj) else None
    doc["grid_best"] = {
        "stages": int(data["grid_n_stages"]) or None,
        key: _num(grid_nat) if grid_nat is not None else None,
        "design": {
            k: _num(v)
            for k, v in zip(problem.design_names, np.asarray(data["grid_design"]), strict=True)
        }
        if grid_nat is not None
        else None,
        "fractions": [_num(x) for x in np.asarray(data["grid_fractions"]) if x > 0]
        if grid_nat is not None
        else None,
        "points_per_variable": cfg.optimize.grid_points,
        "alloc_resolution": cfg.optimize.grid_alloc_resolution,
        "note": "full simplex allocation grid for up to 3 stages, uniform split beyond",
    }
    opt_val = doc["optimized"].get(key)
    if grid_nat is None:
        beats = doc["optimized"]["feasible"]
    elif opt_val is None:
        beats = False
    else:
        beats = (
            opt_val <= grid_nat * (1 + 1e-12)
            if problem.mode == "target"
            else opt_val >= grid_nat * (1 - 1e-12)
        )
    doc["optimizer_beats_grid"] = bool(beats)
    doc["evaluations"] = {
        "grid_model_evaluations": int(data["grid_n_evaluations"]),
        "grid_power_curves": int(data["grid_n_power_curves"]),
        "optimizer_value_and_gradient_evaluations": int(results["codesign"].n_evaluations),
        "allocation_value_and_gradient_evaluations": int(results["allocation"].n_evaluations)
        if "allocation" in results
        else 0,
        "note": "one model evaluation = power curve (BEMT at 24 RPMs) + staging recursion; "
        "the grid builds one power curve per design and reuses it for every allocation",
    }
    base_v = doc["baseline"].get(key)
    free_v = doc.get("free_allocation", {}).get(key)
    doc["gains_pct"] = {
        "free_allocation_vs_uniform": _pct(free_v, base_v, problem.mode),
        "codesign_vs_paper_propeller": _pct(opt_val, free_v, problem.mode)
        if free_v is not None
        else None,
        "optimized_vs_baseline": _pct(opt_val, base_v, problem.mode),
    }
    doc["settings"] = dataclasses.asdict(cfg.optimize)
    doc["optimizer"] = {
        "method": "augmented Lagrangian (PHR), Adam inner steps, box by projection",
        "feasibility_tolerance": FEASIBILITY_TOL,
        "multiplier_note": "constraints[...].multiplier: sum over stages of the final "
        "multipliers of the best lane (normalised objective per unit relative relaxation)",
    }
    doc["warnings"] = bound_warnings(cfg, doc) + parts_warnings(doc)
    return doc


def parts_warnings(doc: dict) -> list[str]:
    """A console line when the optimised design's parts lie outside the catalogue span of a
    scaling law: their masses and motor constants are then extrapolated (docs/scaling.md)."""
    parts = doc.get("optimized", {}).get("parts") or {}
    out = parts.get("laws_out_of_range") or []
    if not out:
        return []
    return [
        f"warning: the optimized design's parts lie outside the catalogue span of the scaling "
        f"law{'s' if len(out) > 1 else ''} for {', '.join(out)} (docs/scaling.md): their "
        "masses and constants are extrapolated there"
    ]


def _axis_label(key: str) -> str:
    """'total_battery_mass_kg' -> 'total battery mass [kg]' (the unit suffix as a bracket)."""
    for suffix, unit in (("_kg", "kg"), ("_min", "min"), ("_h", "h")):
        if key.endswith(suffix):
            return f"{key[: -len(suffix)].replace('_', ' ')} [{unit}]"
    return key.replace("_", " ")


def plot_convergence(problem: CodesignProblem, results: dict, path, doc) -> None:
    """Objective and constraint violation vs step (best start per stage count), atomically."""
    path = pathlib.Path(path)
    fig, (ax1, ax2) = new_figure(2, 1, figsize=(7, 6), sharex=True)
    for c, (name, res) in zip(("C0", "C1"), results.items(), strict=False):
        ho = np.asarray(res.history_obj)
        hv = np.asarray(res.history_violation)
        if ho.size == 0:
            continue
        nat = np.vectorize(lambda v: natural_objective(problem, v))(ho)
        j = best_lane(res)
        j = j if j >= 0 else int(np.argmin(ho[-1]))
        for k in range(nat.shape[1]):
            ax1.plot(nat[:, k], color=c, alpha=0.12, lw=0.7)
        ax1.plot(nat[:, j], color=c, lw=1.8, label=f"{name}: best lane (I = {int(res.n_lane[j])})")
        ax2.semilogy(np.maximum(hv[:, j], 1e-12), color=c, lw=1.2, label=name)
    base = doc["baseline"].get(doc["objective"])
    if base is not None:
        ax1.axhline(base, color="k", ls="--", lw=1, label="baseline (paper prop, uniform)")
    ax1.set_ylabel(_axis_label(doc["objective"]))
    ax1.set_title(f"{doc['case']}: co-design convergence (all lanes faint)")
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=8)
    ax2.set_xlabel("optimizer step")
    ax2.set_ylabel("largest constraint violation [-]\n(0 shown as 1e-12)")
    ax2.grid(alpha=0.3, which="both")
    ax2.legend(fontsize=8)
    save_figure(fig, path, dpi=110, bbox_inches="tight")


def codesign_case(cfg, out_dir=None, *, progress: bool = False, **optimize_overrides) -> dict:
    """Run the co-design of one config (``optimize_overrides`` replace ``[optimize]`` keys) and
    return the ``optimize.json`` document (outputs written to ``out_dir`` when given)."""
    if optimize_overrides:
        cfg = dataclasses.replace(
            cfg, optimize=dataclasses.replace(cfg.optimize, **optimize_overrides)
        )
    if out_dir is None:
        with tempfile.TemporaryDirectory() as tmp:
            return run_optimize(cfg, pathlib.Path(tmp), progress=progress)
    return run_optimize(cfg, pathlib.Path(out_dir), resume=True, progress=progress)
