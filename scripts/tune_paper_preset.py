"""Search the numbers of the "paper" preset (SPEC §5): geometric errors that reproduce
Table V "before", and reducer transmission errors that the paper's method (linear
identification + IDW) cannot remove, so that "after" looks like Table V too.

Run: python scripts/tune_paper_preset.py [--trials N]. Prints the best candidate as Python
literals for src/fourrrr/presets.py. Deterministic for a given --seed.
"""
from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from fourrrr.calibration import calibrate
from fourrrr.geometry import Geometry, random_errors
from fourrrr.kinematics import forward, inverse
from fourrrr.nongeometric import NonGeometric

XS = np.arange(-60, 61, 20.0)
PLAN = np.array([[x, y, 0.0] for y in XS for x in XS if not (x == 0 and y == 0)])
G = np.linspace(-60, 60, 25)
DENSE = np.array([[x, y, 0.0] for y in G for x in G])
TARGET = np.array([0.29, 0.39, 0.30, 0.16, 0.14, 0.14])  # before dx, dy range mm, |dphi| deg; after same


def poses(g: Geometry, ng: NonGeometric, a: np.ndarray) -> np.ndarray:
    rest = ng.rest_angles(a, g.dalpha, np.random.default_rng(0))
    return forward(g, rest - g.dalpha)


def metrics(g: Geometry, ng: NonGeometric) -> np.ndarray:
    a = inverse(Geometry.nominal(), PLAN)
    meas = poses(g, ng, a)
    e = meas - PLAN
    comp, _ = calibrate(PLAN, a, meas, "paper")
    after = poses(g, ng, comp.command(DENSE)) - DENSE
    return np.array([np.ptp(e[:, 0]), np.ptp(e[:, 1]), np.degrees(np.abs(e[:, 2]).max()),
                     np.ptp(after[:, 0]), np.ptp(after[:, 1]), np.degrees(np.abs(after[:, 2]).max())])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    base_ng = NonGeometric(noise_on=False, clearance_on=False)
    best = (np.inf, None)
    for t in range(args.trials):
        d = random_errors(rng, np.radians(rng.uniform(0.03, 0.12)), rng.uniform(0.03, 0.15))
        d[0::7] += np.radians(rng.uniform(-0.12, 0.12))  # common-mode zero offset (assembly)
        period = 2 * np.pi / rng.choice([24, 30, 36, 45, 60, 72, 90])
        amp1 = np.radians(rng.uniform(0.01, 0.08)) * rng.uniform(0.7, 1.3, 4)
        amp2 = amp1 * rng.uniform(0.0, 0.4)
        ph = rng.uniform(0, 2 * np.pi) + rng.normal(0, rng.uniform(0, 1.0), (4, 2))
        ng = replace(base_ng, transmission_amp_rad=np.stack([amp1, amp2], 1), transmission_phase_rad=ph,
                     transmission_period_rad=period)
        try:
            m = metrics(Geometry.from_errors(d), ng)
        except ValueError:
            continue
        cost = float(np.sum(np.log(m / TARGET) ** 2))
        if cost < best[0]:
            best = (cost, (d, ng, m))
            print(f"trial {t}: cost {cost:.4f} metrics {np.round(m, 3)} period 2pi/{2 * np.pi / period:.0f}")
    # Local refinement: scale the geometric errors and the transmission amplitudes, shift phases.
    for t in range(args.trials):
        cost0, (d0, ng0, _) = best
        d = d0 * rng.uniform(0.9, 1.1, d0.shape)
        ng = replace(ng0, transmission_amp_rad=ng0.transmission_amp_rad * rng.uniform(0.9, 1.1),
                     transmission_phase_rad=ng0.transmission_phase_rad + rng.normal(0, 0.05, (4, 2)))
        try:
            m = metrics(Geometry.from_errors(d), ng)
        except ValueError:
            continue
        cost = float(np.sum(np.log(m / TARGET) ** 2))
        if cost < cost0:
            best = (cost, (d, ng, m))
            print(f"refine {t}: cost {cost:.4f} metrics {np.round(m, 3)}")
    cost, (d, ng, m) = best
    np.set_printoptions(precision=17, floatmode="unique", linewidth=100)
    print("PAPER_ERRORS =", repr(d))
    print("amp =", repr(ng.transmission_amp_rad), "\nphase =", repr(ng.transmission_phase_rad),
          "\nperiod =", repr(ng.transmission_period_rad))


if __name__ == "__main__":
    main()
