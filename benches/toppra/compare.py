#!/usr/bin/env python3
"""TOPP-RA against feedopt on the sample passes (a development benchmark; CI never runs it).

TOPP-RA (PyPI `toppra`) finds the time-optimal parametrization of a path under velocity and
acceleration limits. Without a jerk limit its time is a lower bound on any jerk-limited time
along the same path, so it tells how close feedopt's optimizers and its own jerk-limited
reference (`optim::yardstick`) come to the physical limit.

Usage:

    YARDSTICK_EXPORT=target/toppra cargo bench --bench yardstick -- --test
    python3 benches/toppra/compare.py target/toppra

The bench writes, per part and pass, the reference x_d(s), y_d(s) both optimizers follow
(s in mm of its own arc length, position mm, tangent dx_d/ds, dy_d/ds), the limits and
feedopt's cycle times (yardstick, SLP, caps) at the machine's jerk limit and at J = 1e9.

# The constraint sets, made to match

feedopt's exact check (src/optim/check.rs) bounds, sample by sample, the path feed ds/dt by
F, the accelerations d²x/dt², d²y/dt² (each axis) and d²s/dt² (along the path) by A, and the
jerks of the same three by J. Here the path is the curve q(s) = (x_d(s), y_d(s), s) in three
"joints": a JointVelocityConstraint holds q̇_3 = ṡ within F (x and y have no feed limit of
their own in the check, so theirs is left open) and a JointAccelerationConstraint holds all
three q̈ within A. That is the check's set without jerk, and in continuous time. Both ends at
rest, as feedopt's profiles are.

The path is the exported points interpolated by cubic Hermite splines through their
positions and tangents (the points are 5 µm apart and finer where the tangent turns, down to
10 nm at blended kinks), and TOPP-RA's grid is those same points, so every blend and curvature
step is resolved. The time is that of TOPP-RA's profile (ṡ at the grid points, constant
path acceleration between them): Σ 2Δs / (ṡ_i + ṡ_{i+1}).
"""

import json
import pathlib
import sys
import time

import numpy as np
import toppra
import toppra.algorithm
import toppra.constraint
from scipy.interpolate import CubicHermiteSpline

PASSES = [(part, p) for part in ("airfoil", "tensile", "gear", "gear_m4") for p in (0, 2, 5)]


class HermitePath(toppra.interpolator.AbstractGeometricPath):
    """q(s) = (x_d(s), y_d(s), s), cubic Hermite through the exported points and tangents."""

    def __init__(self, pts):
        s = pts[:, 0]
        self.s = s
        self.x = CubicHermiteSpline(s, pts[:, 1], pts[:, 3])
        self.y = CubicHermiteSpline(s, pts[:, 2], pts[:, 4])

    def __call__(self, ss, order=0):
        ss = np.asarray(ss, dtype=float)
        ident = [ss, np.ones_like(ss), np.zeros_like(ss)][min(order, 2)]
        return np.stack([self.x(ss, order), self.y(ss, order), ident], axis=-1)

    @property
    def dof(self):
        return 3

    @property
    def path_interval(self):
        return np.array([self.s[0], self.s[-1]])

    @property
    def waypoints(self):
        return None


def toppra_time(pts, feed, acc):
    """TOPP-RA's time-optimal time (s) along the points under feed and acceleration."""
    path = HermitePath(pts)
    open_feed = 10.0 * feed
    vel = toppra.constraint.JointVelocityConstraint(
        np.array([[-open_feed, open_feed], [-open_feed, open_feed], [-feed, feed]])
    )
    accel = toppra.constraint.JointAccelerationConstraint(np.array([[-acc, acc]] * 3))
    instance = toppra.algorithm.TOPPRA(
        [vel, accel], path, gridpoints=path.s, parametrizer="ParametrizeConstAccel"
    )
    # The path velocities ṡ at the grid points (not their squares).
    _, sd, _ = instance.compute_parameterization(0.0, 0.0)
    if sd is None:
        raise RuntimeError("TOPP-RA found no parametrization")
    sd = np.maximum(sd, 0.0)
    ds = np.diff(path.s)
    return float(np.sum(2.0 * ds / (sd[:-1] + sd[1:])))


def main():
    if len(sys.argv) != 2:
        sys.exit("usage: compare.py DIR (the YARDSTICK_EXPORT folder of the yardstick bench)")
    folder = pathlib.Path(sys.argv[1])
    header = (
        "| part/pass | TOPP-RA s | yardstick/T | SLP/T | caps/T (real J) "
        "| yardstick/T | SLP/T | caps/T (J 1e9) | TOPP-RA compute s |"
    )
    print(header)
    print("|---" * 9 + "|")
    for part, p in PASSES:
        data = json.loads((folder / f"{part}_{p}.json").read_text())
        pts = np.array(data["points"], dtype=float)
        lim = data["limits"]
        started = time.perf_counter()
        t = toppra_time(pts, lim["feed_mm_s"], lim["acc_mm_s2"])
        compute = time.perf_counter() - started
        real, lifted = data["real_jerk"], data["jerk_1e9"]
        ratios = [
            r[k] / t for r in (real, lifted) for k in ("yardstick_s", "slp_s", "caps_s")
        ]
        print(
            f"| {part}/{p} | {t:.3f} | "
            + " | ".join(f"{x:.4f}" for x in ratios)
            + f" | {compute:.1f} |"
        )


if __name__ == "__main__":
    main()
