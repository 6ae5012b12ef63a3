"""wipmj from Python: the example of docs/api.md, runnable as a script (the tests run it).

python examples/notebook.py [OUT_DIR]
"""

import sys
from pathlib import Path

import numpy as np

from wipmj import api

out = Path(sys.argv[1] if len(sys.argv) > 1 else "notebook-out")
out.mkdir(exist_ok=True)

# A robot (the built-in one; api.load_robot("my_robot.xml") reads yours by the same names).
robot = api.load_robot()
print(f"robot: M = {robot.params.M} kg, L = {robot.params.L} m, wheels R = {robot.params.R} m")

# The paper's scenario, shortened, on contact physics, with the paper's law; logged to MCAP.
result = api.run("paper", controller="backstepping", plant="mujoco", robot=robot, duration_s=5.0, mcap=out / "run.mcap")
s = result.summary
print(
    f"paper's law on MuJoCo: {s['status']}, converged from t = {s['t_converge_s']:.2f} s, "
    f"peak wheel torque {s['peak_wheel_torque_nm']:.1f} N m"
)
print(
    f"tilt after 1 s: {np.interp(1.0, result.t, result.tilt_deg):.3f} deg; varpi_hat at the end "
    f"{result.estimates['varpi'][-1]:.2f} kg m"
)

# A scenario of your own, as TOML text: a 15 deg start on the analytic full model, our weighted law.
mine = api.load_scenario("""
name = "steep-start"
duration_s = 5.0
[initial]
alpha_deg = 15.0
[reference]
theta_rate_rad_s = 0.4
""")
steep = api.run(mine, controller="backstepping-weighted", plant="full")
print(f"steep start, ours on the full model: {steep.summary['status']}, t_converge {steep.summary['t_converge_s']} s")

# Many episodes at once: the paper's law from initial estimates at 0, 0.5 and 2 x their true values.
rows = api.batch_run("paper", "backstepping", [{"initial_fraction": f} for f in (0.0, 0.5, 2.0)], threads=2)
print("initial estimates 0 / 0.5 / 2 x: t_converge", [r["t_converge_s"] for r in rows], "s")
