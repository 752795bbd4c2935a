"""RotorPy 3.0.0's `Multirotor.step()`: wall time of one 1 ms step, the peer of benches/physics.rs
`rk4_step_flying` (one 1 ms RK4 step of the bench's full model).

The vehicle is the bench's Iris-like airframe (fixtures/airframes/iris-x.toml: mass, inertia, rotor positions
and spins, thrust and drag coefficients, motor time constant, speed limits; rotor drag and frame drag from
its [aero] table), with RotorPy's aerodynamics and ground contact on, commanded by rotor speeds, in forward
flight at 10 m in wind. `step()` integrates with scipy's solve_ivp (RK45) each call, RotorPy's default.
Prints one JSON object: median and spread over repeats.

Usage: python benchmarks/python/rotorpy_step.py [--airframe FILE] [--steps N] [--repeats R]
"""

import argparse
import json
import math
import statistics
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import rotorpy
from rotorpy.vehicles.multirotor import Multirotor

AIR_DENSITY_KG_M3 = 1.225
GRAVITY_M_S2 = 9.80665


def iris_params(airframe: dict) -> dict:
    """RotorPy's quad_params for the bench's airframe (FRD body → RotorPy's FLU: y and z negated)."""
    ixx, iyy, izz = airframe["inertia_diag_kg_m2"]
    rotors = sorted(airframe["rotor"], key=lambda r: r["output"])
    b = airframe["thrust_coeff_n_per_rad2_s2"]
    hover = math.sqrt(airframe["mass_kg"] * GRAVITY_M_S2 / (4 * b))
    aero = airframe["aero"]
    # Rotor drag per rotor, N/(rad/s · m/s): the bench's flapping drag T·k_f shared by four rotors at hover.
    k_d = b * hover * aero["flapping_coeff_rad_per_m_s"]
    cd = [0.5 * AIR_DENSITY_KG_M3 * a for a in aero["drag_area_frd_m2"]]
    return {
        "mass": airframe["mass_kg"],
        "Ixx": ixx, "Iyy": iyy, "Izz": izz, "Ixy": 0.0, "Ixz": 0.0, "Iyz": 0.0,
        "num_rotors": 4,
        "rotor_radius": 0.12,
        "rotor_pos": {
            f"r{r['output'] + 1}": np.array([r["position_frd_m"][0], -r["position_frd_m"][1],
                                              -r["position_frd_m"][2]])
            for r in rotors
        },
        # Reaction torque about z-up: a rotor spinning CCW seen from above yaws the body CW (negative).
        "rotor_directions": np.array([-1 if r["spin"] == "ccw" else 1 for r in rotors]),
        "rI": np.array([0.0, 0.0, 0.0]),
        "c_Dx": cd[0], "c_Dy": cd[1], "c_Dz": cd[2],
        "k_eta": b,
        "k_m": airframe["drag_coeff_nm_per_rad2_s2"],
        "k_d": k_d,
        "k_z": k_d,
        "k_h": 0.0,
        "k_flap": aero["flapping_stiffness_nm_per_rad"] * aero["flapping_coeff_rad_per_m_s"] / hover,
        "tau_m": airframe["motor"]["time_constant_up_s"],
        "rotor_speed_min": 0.0,
        "rotor_speed_max": airframe["motor"]["max_speed_rad_s"],
        "motor_noise_std": 0.0,
    }, hover


def main() -> None:
    parser = argparse.ArgumentParser()
    root = Path(__file__).resolve().parents[2]
    parser.add_argument("--airframe", default=str(root / "fixtures/airframes/iris-x.toml"))
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--dt", type=float, default=0.001)
    args = parser.parse_args()

    with open(args.airframe, "rb") as f:
        params, hover = iris_params(tomllib.load(f))
    initial = {
        "x": np.array([0.0, 0.0, 10.0]),
        "v": np.array([3.0, -0.5, 0.2]),
        "q": np.array([0.025, 0.05, 0.15, 0.987]) / np.linalg.norm([0.025, 0.05, 0.15, 0.987]),
        "w": np.array([0.1, 0.05, -0.2]),
        "wind": np.array([2.0, 1.0, 0.0]),
        "rotor_speeds": np.full(4, hover),
    }
    vehicle = Multirotor(params, initial_state=initial, control_abstraction="cmd_motor_speeds",
                         aero=True, enable_ground=True)
    control = {"cmd_motor_speeds": np.array([hover + 5, hover - 5, hover + 3, hover - 3])}

    state = {k: v.copy() for k, v in initial.items()}
    for _ in range(50):  # warm-up
        state = vehicle.step(state, control, args.dt)
    per_step_us = []
    for _ in range(args.repeats):
        state = {k: v.copy() for k, v in initial.items()}
        start = time.perf_counter()
        for _ in range(args.steps):
            state = vehicle.step(state, control, args.dt)
        per_step_us.append((time.perf_counter() - start) / args.steps * 1e6)
    print(json.dumps({
        "figure": "rotorpy_step",
        "rotorpy": getattr(rotorpy, "__version__", "3.0.0"),
        "python": sys.version.split()[0],
        "dt_s": args.dt,
        "steps": args.steps,
        "step_us": {
            "median": statistics.median(per_step_us), "min": min(per_step_us),
            "max": max(per_step_us), "n": len(per_step_us),
        },
        "final_altitude_m": float(state["x"][2]),
    }))


if __name__ == "__main__":
    main()
