"""The claims suite's Lyapunov gate against every sign mutant of the paper's update and control laws.

Each single-sign mutant of the lines of controllers/laws.py tagged (26)-(30), (46)-(50)
(tests/test_controllers.py makes them) runs the identity episodes of the claims suite on the paper
plant (3 s at h, h/2, h/4); printed: the identity residual relative to the dissipation integral at
the model's step h and in the continuous-time limit, per subsystem, and the verdict at
claims.IDENTITY_TOL. docs/claims.md quotes the table.

    python scripts/identity_mutants.py     # ~1 min
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.test_controllers import sign_mutants  # noqa: E402
from wipmj import scenario  # noqa: E402
from wipmj.catalog import make_controller  # noqa: E402
from wipmj.loop.runner import run_episode  # noqa: E402
from wipmj.robot import plants
from wipmj.studies import claims


def relative_residuals(law) -> dict:
    runs = {}
    sc = scenario.replace_duration(scenario.load("paper"), claims.IDENTITY_S)
    for n in claims.TIMESTEP_DIVISORS:
        plant = plants.make_plant("paper", None, sc, n)
        ctrl = make_controller("backstepping", plant.params, sc.controller)
        if law is not None:
            ctrl._law = law
        runs[n] = run_episode(plant, ctrl, sc, engine="python" if law is not None else "auto")
    ident = claims.identity(make_controller("backstepping", plant.params, sc.controller), runs)
    out = {"status": runs[1].status}
    for k in ("2", "4"):
        d = float(ident[f"D{k}"][-1])
        out[f"h{k}"] = float(abs(ident[f"R{k}"]).max()) / d
        out[f"inf{k}"] = float(abs(ident[f"Rinf{k}"]).max()) / d
    return out


def main() -> None:
    print(f"{'mutant':26s} {'status':6s} {'V2: at h':>9s} {'h -> 0':>9s} {'V4: at h':>9s} {'h -> 0':>9s}  verdict")
    for label, law in [("the paper's law", None), *sign_mutants()]:
        r = relative_residuals(law)
        fails = r["status"] != "ok" or max(r["inf2"], r["inf4"]) > claims.IDENTITY_TOL
        print(
            f"{label:26s} {r['status']:6s} {r['h2']:9.1e} {r['inf2']:9.1e} {r['h4']:9.1e} {r['inf4']:9.1e}  "
            + ("fails" if fails else "holds")
        )


if __name__ == "__main__":
    main()
