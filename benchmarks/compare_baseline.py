"""Compare today's fast engine against saved Theta_hat trajectories (a speed change's check).

``python benchmarks/compare_baseline.py BASELINE.npz`` runs every law of sim-a and sim-b
(fast engine) and the three controllers of section VI on exp-1 and exp-2 (fast and
sampled engines), and prints, per run, the largest |Theta_hat(15) - saved| and the
largest difference over the whole trajectory; it exits 1 if any Theta_hat(15) is off
by more than ``--tol`` (default 1e-5). ``--write BASELINE.npz`` saves the current
values in the same format (keys ``"<scenario>/<law>/theta"``, ``".../u"``, ``".../q"``).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

import servolab as sl

LAWS = ["gradient", "sigma", "emod", "proposed", "finite-time", "drem", "drem-ft", "composite"]


#: Section VI: each controller on two experiments, through both engines that run them.
CONTROLLERS = ["adaptive", "finite-time", "pid"]


def runs():
    for name in ("sim-a", "sim-b"):
        for law in LAWS:
            yield f"{name}/{law}", sl.simulate(sl.scenarios.get(name, law=law))
    for name in ("exp-1", "exp-2"):
        for ctrl in CONTROLLERS:
            sc = sl.scenarios.get(name, controller=ctrl)
            for engine in ("fast", "sampled"):
                yield f"{name}/{ctrl}/{engine}", sl.simulate(sc, engine)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("baseline", help="the .npz file of saved trajectories")
    ap.add_argument("--tol", type=float, default=1e-5, help="allowed |Theta_hat(15) diff|")
    ap.add_argument("--write", action="store_true", help="write the baseline instead")
    args = ap.parse_args()
    if args.write:
        out = {}
        for key, res in runs():
            out[f"{key}/theta"], out[f"{key}/u"], out[f"{key}/q"] = res.theta_hat, res.u, res.q
        np.savez(args.baseline, **out)
        return 0
    saved = np.load(args.baseline)
    worst = worst_rel = 0.0
    for key, res in runs():
        ref = saved[f"{key}/theta"]
        end = float(np.max(np.abs(res.theta_hat[-1] - ref[-1])))
        whole = float(np.max(np.abs(res.theta_hat - ref)))
        rel = 0.0
        for name, now in (("theta", res.theta_hat), ("u", res.u), ("q", res.q)):
            old = saved[f"{key}/{name}"]
            if old.shape != now.shape:
                rel = np.inf
                continue
            scale = max(float(np.max(np.abs(old))), 1e-300)
            rel = max(rel, float(np.max(np.abs(now - old))) / scale)
        worst, worst_rel = max(worst, end), max(worst_rel, rel)
        flag = "" if end <= args.tol else "   <-- above tol"
        print(f"{key:22s} |dTheta(15)| {end:.2e}  max over run {whole:.2e}  "
              f"relative (theta, u, q) {rel:.2e}{flag}", flush=True)  # fmt: skip
    print(f"worst |dTheta(15)| = {worst:.2e} (tol {args.tol:g}); worst relative {worst_rel:.2e}")
    return 0 if worst <= args.tol else 1


if __name__ == "__main__":
    sys.exit(main())
