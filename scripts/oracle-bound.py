#!/usr/bin/env python3
"""An upper bound on what any allocation could have achieved on a flown mission.

usage: scripts/oracle-bound.py RESULTS.json SCENARIO.toml [RESULTS.json SCENARIO.toml ...]
       (Python 3.11+, numpy, scipy)

Proposition 6 compares a mission's J_A (the smallest task RSI at t_f) with J*_LHR of a
dummy problem: every survivor at efficiency 1, its flight cut short by the task's position
radius. That dummy ignores that every agent must stand on its own work position, so a
bound J_A / J*_LHR below some value need not mean that a better allocation existed.

This script solves, with HiGHS (scipy.optimize.linprog), the linear relaxation of the
oracle's problem: knowing from t = 0 which agents survive, put each survivor on at most
one work position and each position under at most one survivor so as to maximise the
smallest task RSI at t_f, each agent flying a straight line from its start to its
position. Straight lines are never longer than any flight, the relaxation is never below
the integer optimum and the oracle knows more than any online algorithm: so no mission of
this scenario can end with a J_A above this value, UB. It reads the model (g_side,
k_a_loss_per_km) from the scenario and everything else from results.json, and prints J_A,
Prop. 6's J*_LHR recomputed (straight lines; equal to results.json's when no obstacle
lies in the way), UB, UB / J*_LHR (the largest bound any mission could reach) and J_A / UB.
"""
import json
import math
import sys
import tomllib

import numpy as np
from scipy.optimize import linprog
from scipy.sparse import lil_matrix


def dist(a, b):
    return math.hypot(a[0] - b[0], a[1] - b[1])


def bound(results_path, scenario_path):
    r = json.load(open(results_path))
    model = tomllib.load(open(scenario_path, "rb"))["model"]
    g, loss, d_min = model["g_side"], model["k_a_loss_per_km"], model["d_min"]
    # Agents that failed, or whose flight records end early (`unrecorded_from`), are no survivors.
    survivors = [a for a in r["agents"] if a["failed_at"] is None and a.get("unrecorded_from") is None]
    tasks = r["tasks"]
    req = [t["requirement"] for t in tasks]

    # Prop. 6's dummy J*_LHR, with straight lines.
    num = 0.0
    for a in survivors:
        p, w0 = a["samples"][0]["p"], a["k_a0"] * g / d_min**2
        best = 0.0
        for t in tasks:
            r_p = max(dist(q, t["center"]) for q in t["positions"])
            d = max(dist(p, t["center"]) - r_p, 0.0)
            best = max(best, w0 - loss * d / 1000.0 * g / d_min**2)
        num += best
    dummy = num / sum(req)

    # max z: sum of each task's contributions / R_j >= z; each agent on at most one
    # position, each position under at most one agent; 0 <= x <= 1.
    positions = [(j, q) for j, t in enumerate(tasks) for q in t["positions"]]
    n, m, k = len(survivors), len(positions), len(tasks)
    nv = n * m + 1
    a_ub = lil_matrix((k + n + m, nv))
    b_ub = np.zeros(k + n + m)
    for i, a in enumerate(survivors):
        p = a["samples"][0]["p"]
        for col, (j, q) in enumerate(positions):
            k_a = max(a["k_a0"] - loss * dist(p, q) / 1000.0, 0.0)
            w = k_a * g / max(dist(q, tasks[j]["center"]), 1e-9) ** 2 / req[j]
            a_ub[j, i * m + col] = -w
            a_ub[k + i, i * m + col] = 1.0
            a_ub[k + n + col, i * m + col] = 1.0
    for j in range(k):
        a_ub[j, nv - 1] = 1.0
    b_ub[k:] = 1.0
    c = np.zeros(nv)
    c[-1] = -1.0
    sol = linprog(c, A_ub=a_ub.tocsr(), b_ub=b_ub, bounds=[(0, 1)] * (n * m) + [(0, None)],
                  method="highs")
    if sol.status != 0:
        raise SystemExit(f"{results_path}: the linear program was not solved: {sol.message}")
    ub = -sol.fun
    j_a = r["outcome"]["j_a"]
    return {
        "J_A": j_a,
        "J*_LHR": dummy,
        "J*_LHR (results.json)": r["outcome"]["dummy_lhr_survivors"],
        "UB": ub,
        "UB / J*_LHR": ub / dummy,
        "J_A / J*_LHR": j_a / dummy,
        "J_A / UB": j_a / ub,
    }


def main(argv):
    if len(argv) < 2 or len(argv) % 2:
        raise SystemExit(__doc__)
    for res, scen in zip(argv[0::2], argv[1::2]):
        out = bound(res, scen)
        print(res + ": " + ", ".join(f"{k} {v:.4f}" for k, v in out.items()))


if __name__ == "__main__":
    main(sys.argv[1:])
