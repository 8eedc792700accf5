#!/usr/bin/env python3
"""Re-checks a mission's results.json on its own, independently of the Rust code.

usage: scripts/verify-results.py RESULTS.json [RESULTS.json ...]   (Python 3, numpy)

Within a sample step every agent holds the control u of the step's first sample, so its
true motion is p + v*tau + u*tau^2/2 (tau in [0, dt_sample]). This script checks that the
samples follow that motion, then evaluates it at 200 points per step for every pair of
live agents and every obstacle, and prints the smallest separation (with the pair and the
time), the smallest obstacle clearance, the largest speed and control, and whether the
mission kept r_col, the obstacles and the limits. Exit status 1 if it did not.
"""
import json
import sys

import numpy as np

SUB = 200


def verify(path):
    r = json.load(open(path))
    dt, r_col = r["dt_sample"], r["r_col"]
    times = sorted({s["t"] for a in r["agents"] for s in a["samples"]})
    index = {t: k for k, t in enumerate(times)}
    n, T = len(r["agents"]), len(times)
    P = np.full((n, T, 2), np.nan)
    V, U = P.copy(), P.copy()
    for i, a in enumerate(r["agents"]):
        for s in a["samples"]:
            k = index[s["t"]]
            P[i, k], V[i, k], U[i, k] = s["p"], s["v"], s["u"]
    # A step is flown when the agent has samples at both of its ends.
    flown = ~np.isnan(P[:, 1:, 0]) & ~np.isnan(P[:, :-1, 0])
    p_end = P[:, :-1] + V[:, :-1] * dt + 0.5 * U[:, :-1] * dt * dt
    v_end = V[:, :-1] + U[:, :-1] * dt
    m = flown[..., None]
    dynamics = max(
        float(np.max(np.where(m, np.abs(p_end - P[:, 1:]), 0.0))),
        float(np.max(np.where(m, np.abs(v_end - V[:, 1:]), 0.0))),
    )
    speed = float(np.nanmax(np.linalg.norm(V, axis=2)))
    control = float(np.max(np.where(flown, np.linalg.norm(np.nan_to_num(U[:, :-1]), axis=2), 0.0)))
    tau = np.linspace(0.0, dt, SUB + 1)
    obstacles = [(np.array(o["center"]), o["radius"]) for o in r["obstacles"]]
    # Two agents farther apart than this at a step's start cannot come within r_col in it.
    reach = 2 * r["v_max"] * dt + r["u_max"] * dt * dt + r_col
    sep, worst, clearance = np.inf, None, np.inf
    for k in range(T - 1):
        ids = np.nonzero(flown[:, k])[0]
        if len(ids) == 0:
            continue
        path = (P[ids, k][:, None] + V[ids, k][:, None] * tau[None, :, None]
                + 0.5 * U[ids, k][:, None] * (tau**2)[None, :, None])
        for c, radius in obstacles:
            clearance = min(clearance, float(np.linalg.norm(path - c, axis=2).min()) - radius)
        if len(ids) > 1:
            start = P[ids, k]
            near = np.linalg.norm(start[:, None] - start[None], axis=2) < reach
            a, b = np.nonzero(np.triu(near, 1))
            if len(a):
                d = np.linalg.norm(path[a] - path[b], axis=2).min(axis=1)
                j = int(d.argmin())
                if d[j] < sep:
                    sep = float(d[j])
                    worst = (times[k], r["agents"][ids[a[j]]]["id"], r["agents"][ids[b[j]]]["id"])
    tol = 1e-6
    holds = (sep >= r_col - tol and clearance >= -tol and dynamics <= 1e-6
             and speed <= r["v_max"] * (1 + tol) and control <= r["u_max"] * (1 + tol))
    return dict(min_separation=sep, closest=worst, min_obstacle_clearance=clearance,
                max_speed=speed, max_control=control, sample_error=dynamics, holds=holds)


def main():
    if len(sys.argv) < 2:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    ok = True
    for path in sys.argv[1:]:
        try:
            v = verify(path)
        except (OSError, ValueError, KeyError, TypeError) as e:
            print(f"{path}: cannot check: {e!r}", file=sys.stderr)
            ok = False
            continue
        ok &= v["holds"]
        t, i, j = v["closest"] if v["closest"] else (None, None, None)
        print(f"{path}: min separation {v['min_separation']:.3f} m (agents {i} and {j} at t = {t} s), "
              f"obstacle clearance {v['min_obstacle_clearance']:.3f} m, max speed {v['max_speed']:.4f}, "
              f"max control {v['max_control']:.4f}, samples off the motion by {v['sample_error']:.1e}; "
              f"{'holds' if v['holds'] else 'DOES NOT HOLD'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
