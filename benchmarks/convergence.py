"""Refinement study behind the default solver settings.

``python benchmarks/convergence.py`` halves the fast engine's RK4 step, tightens its error
tolerance ``rk4_tol`` (and, with ``--blocks``, the blocks engine's RK45 tolerances) and
prints how far Theta_hat(t_final) moves. The defaults are converged when halving moves it
less than 1e-4 (the criterion ``tests/engines/test_engines_agree.py`` asserts for the paper's runs).
"""

from __future__ import annotations

import argparse

import numpy as np

import servolab as sl

CASES = [("sim-a", law) for law in ("gradient", "sigma", "emod", "proposed", "finite-time")]
CASES += [("sim-b", law) for law in ("sigma", "emod", "proposed", "finite-time", "gradient")]


def moved(a, b) -> float:
    return float(np.max(np.abs(a.theta_hat[-1] - b.theta_hat[-1])))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", action="store_true", help="also refine the blocks engine (slow)")
    ap.add_argument(
        "--substeps",
        action="store_true",
        help="also show the effect of the sub-steps at velocity reversals",
    )
    args = ap.parse_args()
    print("fast engine: max |Theta_hat(15; h) - Theta_hat(15; h/2)|")
    steps = (4e-4, 2e-4, 1e-4, 5e-5)
    print(f"  {'case':22s}" + "".join(f"{f'{h:.0e}->{h / 2:.0e}':>16s}" for h in steps[:-1]))
    for name, law in CASES:
        runs = []
        for h in steps:
            try:
                sc = sl.scenarios.get(name, law=law, rk4_step=h, sample_dt=2e-3)
            except sl.ScenarioError:  # h off the 1 ms hold of sim-b's noise
                runs.append(None)
                continue
            runs.append(sl.simulate(sc))
        cols = "".join(
            f"{moved(a, b):16.1e}" if a and b else f"{'(off the hold)':>16s}"
            for a, b in zip(runs, runs[1:], strict=False)
        )
        print(f"  {name + ' ' + law:22s}{cols}", flush=True)
    print("\nerror control: max |Theta_hat(15; rk4_tol) - Theta_hat(15; rk4_tol/10)|, h = 2e-4")
    for name, law in (("sim-b", "gradient"), ("sim-b", "finite-time")):
        runs = {
            tol: sl.simulate(sl.scenarios.get(name, law=law, rk4_tol=tol, sample_dt=2e-3))
            for tol in (1e-3, 1e-4, 1e-5, 1e-6)
        }
        cols = "".join(
            f"  {a:.0e}->{b:.0e}: {moved(runs[a], runs[b]):.1e}"
            for a, b in zip(runs, list(runs)[1:], strict=False)
        )
        redone = ", ".join(f"{r.extra['steps_redone']}" for r in runs.values())
        print(f"  {name + ' ' + law:22s}{cols}   (steps redone: {redone} of 75000)", flush=True)
    if args.substeps:
        print("\nwithout sub-steps at q_dot = 0 (refine_substeps=1), same table for sim-a proposed")
        runs = [
            sl.simulate(sl.scenarios.get("sim-a", rk4_step=h, refine_substeps=1, sample_dt=2e-3))
            for h in steps
        ]
        print("  " + "".join(f"{moved(a, b):16.1e}" for a, b in zip(runs, runs[1:], strict=False)))
    if args.blocks:
        print("\nblocks engine (t_final = 2 s): max |Theta_hat(rtol) - Theta_hat(rtol/10)|")
        for law in ("proposed", "finite-time"):
            sc = sl.scenarios.get("sim-a", law=law, t_final=2.0)
            for rtol in (1e-6, 1e-7):
                a = sl.simulate(sc.replace(rtol=rtol, atol=rtol / 100), "blocks")
                b = sl.simulate(sc.replace(rtol=rtol / 10, atol=rtol / 1000), "blocks")
                print(f"  sim-a {law:12s} rtol {rtol:.0e}: {moved(a, b):.1e}", flush=True)


if __name__ == "__main__":
    main()
