"""Search the numbers of the "paper" preset (SPEC §5): geometric errors that reproduce
Table V "before", and reducer transmission errors that the paper's method (linear
identification + IDW) cannot remove, so that "after" looks like Table V too.

Run: python scripts/tune_paper_preset.py [--trials N]. Prints the best candidate as Python
literals for src/fourrrr/robots/presets.py. Deterministic for a given --seed.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from fourrrr.compensation import calibrate
from fourrrr.measure import CALIBRATION_PLAN as PLAN
from fourrrr.measure import dense_grid
from fourrrr.model import forward, inverse
from fourrrr.model.geometry import Geometry, random_errors
from fourrrr.model.nongeometric import NonGeometric

DENSE = dense_grid()
N_CHAINS = Geometry.nominal().n_chains  # the paper's 4RRR: the preset is defined on it
TARGET = np.array([0.29, 0.39, 0.30, 0.16, 0.14, 0.14])  # before dx, dy range mm, |dphi| deg; after same
# Servo slips widen a 625-pose range more than the mean: give the "after" ranges more weight.
COST_WEIGHT = np.array([1.0, 1.0, 1.0, 3.0, 2.0, 1.0])


def cost_of(m: np.ndarray) -> float:
    return float(np.sum(COST_WEIGHT * np.log(m / TARGET) ** 2))


# pose noise of the search [mm, mm, rad]: the fit's weights (measure.FIT_WEIGHT_SIGMA_MM, FIT_WEIGHT_PHI_RAD)
# rounded; the preset was tuned with these numbers
TRACKER_SIGMA = np.array([1.06e-3, 1.06e-3, 1.5e-5])


def poses(g: Geometry, ng: NonGeometric, a: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """True poses for commands (batched; clearance, a µm effect, left out for speed)."""
    rest = ng.rest_angles(a, g.dalpha, rng)
    return forward(g, rest - g.dalpha)


def metrics(g: Geometry, ng: NonGeometric, noise_seeds: int = 1) -> np.ndarray:
    """Table V before (48 poses, measured) and after the paper's method (dense grid, true)."""
    a = inverse(Geometry.nominal(), PLAN)
    out = []
    for s in range(noise_seeds):
        rng = np.random.default_rng(s)
        meas = poses(g, ng, a, rng) + rng.normal(0, 1, PLAN.shape) * TRACKER_SIGMA
        e = meas - PLAN
        comp = calibrate(PLAN, a, meas, "paper")
        after = poses(g, ng, comp.command(DENSE), rng) - DENSE
        out.append(
            [
                np.ptp(e[:, 0]),
                np.ptp(e[:, 1]),
                np.degrees(np.abs(e[:, 2]).max()),
                np.ptp(after[:, 0]),
                np.ptp(after[:, 1]),
                np.degrees(np.abs(after[:, 2]).max()),
            ]
        )
    return np.mean(out, axis=0)


PAPER_BEFORE_MID_MM = np.array([(-0.08 + 0.21) / 2, (-0.17 + 0.22) / 2])  # centre of Table V "before" [mm]


def center_before(d: np.ndarray, ng: NonGeometric) -> np.ndarray:
    """Shift every base joint by one vector so the "before" errors centre on Table V's.

    A common shift of every O_n translates the whole robot exactly: ranges, rotation and the
    calibrated results are unchanged, only the uncalibrated offset moves.
    """
    a = inverse(Geometry.nominal(), PLAN)
    e = poses(Geometry.from_errors(d), replace(ng, noise_on=False), a, np.random.default_rng(0)) - PLAN
    mid = (e[:, :2].min(axis=0) + e[:, :2].max(axis=0)) / 2
    out = d.copy()
    out[4::7] += PAPER_BEFORE_MID_MM[0] - mid[0]
    out[5::7] += PAPER_BEFORE_MID_MM[1] - mid[1]
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--from-preset",
        action="store_true",
        help="skip the random search; refine the current preset with servo and tracker noise on",
    )
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    base_ng = NonGeometric(noise_on=False, clearance_on=False)
    noise_seeds = 1
    best = (np.inf, None)
    if args.from_preset:
        from fourrrr.robots.presets import NO_BACKLASH_PRESET, robot_spec

        spec = robot_spec(NO_BACKLASH_PRESET)  # the preset was tuned without the dead band
        ng = replace(spec.nongeometric, clearance_on=False)
        noise_seeds = 3
        m = metrics(spec.geometry, ng, noise_seeds)
        best = (cost_of(m), (spec.geometry.errors.copy(), ng, m))
        print(f"preset: cost {best[0]:.4f} metrics {np.round(m, 3)}")
    for t in range(0 if args.from_preset else args.trials):
        d = random_errors(rng, np.radians(rng.uniform(0.03, 0.12)), rng.uniform(0.03, 0.15), N_CHAINS)
        d[0::7] += np.radians(rng.uniform(-0.12, 0.12))  # common-mode zero offset (assembly)
        period = 2 * np.pi / rng.choice([24, 30, 36, 45, 60, 72, 90])
        amp1 = np.radians(rng.uniform(0.01, 0.08)) * rng.uniform(0.7, 1.3, N_CHAINS)
        amp2 = amp1 * rng.uniform(0.0, 0.4)
        ph = rng.uniform(0, 2 * np.pi) + rng.normal(0, rng.uniform(0, 1.0), (N_CHAINS, 2))
        ng = replace(
            base_ng,
            transmission_amp_rad=np.stack([amp1, amp2], 1),
            transmission_phase_rad=ph,
            transmission_period_rad=period,
        )
        try:
            m = metrics(Geometry.from_errors(d), ng)
        except ValueError:
            continue
        cost = cost_of(m)
        if cost < best[0]:
            best = (cost, (d, ng, m))
            print(f"trial {t}: cost {cost:.4f} metrics {np.round(m, 3)} period 2pi/{2 * np.pi / period:.0f}")
    # Local refinement: scale the geometric errors and the transmission amplitudes, shift phases.
    for t in range(args.trials):
        cost0, (d0, ng0, _) = best
        d = d0 * rng.uniform(0.9, 1.1, d0.shape)
        ng = replace(
            ng0,
            transmission_amp_rad=ng0.transmission_amp_rad * rng.uniform(0.9, 1.1, (N_CHAINS, 1)),
            transmission_phase_rad=ng0.transmission_phase_rad + rng.normal(0, 0.05, (N_CHAINS, 2)),
        )
        try:
            m = metrics(Geometry.from_errors(d), ng, noise_seeds)
        except ValueError:
            continue
        cost = cost_of(m)
        if cost < cost0:
            best = (cost, (d, ng, m))
            print(f"refine {t}: cost {cost:.4f} metrics {np.round(m, 3)}")
    cost, (d, ng, m) = best
    d = center_before(d, ng)
    np.set_printoptions(precision=17, floatmode="unique", linewidth=100)
    print("PAPER_ERRORS =", repr(d))
    print(
        "amp =",
        repr(ng.transmission_amp_rad),
        "\nphase =",
        repr(ng.transmission_phase_rad),
        "\nperiod =",
        repr(ng.transmission_period_rad),
    )


if __name__ == "__main__":
    main()
