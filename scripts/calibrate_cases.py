"""Apply the documented assumptions/calibrations to the paper-case configs (run once; rewrites
the numbers in stagedrone_jax/configs/*.toml in place, comments untouched).

1. PITCH RULE (every case with no stated pitch): pitch_075_deg = the pitch of best hover figure
   of merit at take-off thrust per rotor, on a 0.5 deg grid from 0 to 25 deg.
2. MOTOR: constant efficiency eta. With a constant eta, endurance scales exactly with eta and
   electrical power with 1/eta, so one evaluation calibrates it:
   - paper_7kg: single-battery endurance = 66 min (paper sec. 3.1);
   - m300_payload: single-battery endurance = 28.8 min (sec. 3.3); m300_no_payload reuses it;
   - jain2020_verification: hover electrical power at 0.98 kg = 159 W (sec. 2.3);
   - paper_15kg, paper_25kg: reuse the 7 kg value (no single-battery figure reported).
3. DERIVED TARGETS: paper_15kg / paper_25kg target_endurance_min = (1 + gain) x our single-battery
   endurance with the reported gains +122 % and +127 %.
"""

import dataclasses
import pathlib
import re

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from stagedrone_jax.aero.bemt import hover_at_thrust  # noqa: E402
from stagedrone_jax.app.case import run_case  # noqa: E402
from stagedrone_jax.io.builders import build_models, build_rotor  # noqa: E402
from stagedrone_jax.io.config import load_config  # noqa: E402
from stagedrone_jax.numerics.units import G0  # noqa: E402

CONFIGS = pathlib.Path(__file__).resolve().parents[1] / "stagedrone_jax" / "configs"


def set_value(name, key, value):
    path = CONFIGS / f"{name}.toml"
    text = path.read_text()
    text, n = re.subn(rf"^({key}\s*=\s*)[-0-9.eE]+", rf"\g<1>{value}", text, count=1, flags=re.M)
    assert n == 1, (name, key)
    path.write_text(text)


def best_pitch(name):
    cfg = load_config(CONFIGS / f"{name}.toml")
    m = build_models(cfg)
    r = cfg.rotor
    thrust = cfg.vehicle.takeoff_mass_kg * G0 / cfg.vehicle.n_rotors

    @jax.jit
    def fm(p):
        rot = build_rotor(dataclasses.replace(cfg, rotor=dataclasses.replace(r, pitch_075_deg=p)))
        return hover_at_thrust(rot, m.polar, thrust, m.atmosphere, m.options).FM

    grid = np.arange(0.0, 25.01, 0.5)
    vals = np.array([float(fm(jnp.asarray(p))) for p in grid])
    return float(grid[int(np.argmax(vals))]), float(vals.max())


def single_min(name):
    return run_case(load_config(CONFIGS / f"{name}.toml"))["single_battery"]["endurance_min"]


def main():
    for name in ["paper_7kg", "paper_15kg", "paper_25kg", "m300_payload"]:
        p, f = best_pitch(name)
        set_value(name, "pitch_075_deg", p)
        print(f"{name}: pitch_075_deg = {p} (FM {f:.3f})")
        if name == "m300_payload":  # same vehicle, same propeller
            set_value("m300_no_payload", "pitch_075_deg", p)
    eta0 = 0.85
    for name in CONFIGS.glob("*.toml"):
        if re.search(r"^efficiency\s*=", name.read_text(), flags=re.M):  # constant-efficiency cases
            set_value(name.stem, "efficiency", eta0)
    e7 = single_min("paper_7kg")
    eta7 = round(eta0 * 66.0 / e7, 4)
    em = single_min("m300_payload")
    eta_m = round(eta0 * 28.8 / em, 4)
    cfg = load_config(CONFIGS / "jain2020_verification.toml")
    doc = run_case(cfg)
    p0 = doc["best_stages_detail"][0]["power_W"]
    eta_j = round(eta0 * p0 / 159.0, 4)
    for name, eta in [
        ("paper_7kg", eta7),
        ("paper_15kg", eta7),
        ("paper_25kg", eta7),
        ("m300_payload", eta_m),
        ("m300_no_payload", eta_m),
        ("jain2020_verification", eta_j),
    ]:
        if eta > 1.0:
            print(f"WARNING {name}: calibrated efficiency {eta} > 1, capped at 1.0")
            eta = 1.0
        set_value(name, "efficiency", eta)
        print(f"{name}: motor.efficiency = {eta}")
    for name, gain in [("paper_15kg", 1.22), ("paper_25kg", 1.27)]:
        e1 = single_min(name)
        target = round((1.0 + gain) * e1, 2)
        set_value(name, "target_endurance_min", target)
        print(f"{name}: single {e1:.2f} min -> target_endurance_min = {target}")


if __name__ == "__main__":
    main()
