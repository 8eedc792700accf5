//! Answers checked against exact solvers: Problem 2 by brute force, MinKP by enumeration,
//! position allocation by the exact assignment.

use std::cmp::Ordering;

use agent::coalition::improve::{best_move, leximin_cmp};
use agent::exact::{brute_force_problem2, exact_minkp};
use agent::minkp::{min_greedy, Item};
use agent::position::{by_sorting, exact, total};
use agent::sim::{Network, Topology};
use rand::Rng;
use swarm_tests::*;

/// On random small instances: the LHR value bounds the optimum, the optimum bounds every
/// answer, the improved answer is at least the paper's, no single move or swap improves the
/// improved answer, and the answer meets Eq. 20 (ᾱ_j ≥ 1) whenever the optimum does.
#[test]
fn coalition_formation_against_brute_force() {
    let mut r = rng(1);
    let (mut sum_paper, mut sum_imp, mut cases) = (0.0, 0.0, 0);
    for case in 0..60 {
        let n = r.random_range(4..=8);
        let t = r.random_range(2..=3);
        let inst = random_instance(&mut r, n, t);
        let (opt, _) = brute_force_problem2(&inst);
        assert!(
            inst.lhr() >= opt - 1e-12,
            "case {case}: LHR {} below the optimum {opt}",
            inst.lhr()
        );
        let net = Network::ideal(MISSION, case);
        let paper = run_instance(&inst, config(false), &Topology::Complete, &net, case);
        let imp = run_instance(&inst, config(true), &Topology::Complete, &net, case);
        let dp = paper
            .agreed()
            .unwrap_or_else(|| panic!("case {case}: paper run did not agree"));
        let di = imp
            .agreed()
            .unwrap_or_else(|| panic!("case {case}: improved run did not agree"));
        let (mp, mi) = (inst.min_rsi(&dp.partition), inst.min_rsi(&di.partition));
        assert!(
            mp <= opt + 1e-12 && mi <= opt + 1e-12,
            "case {case}: answer above the optimum"
        );
        assert!(
            mi >= mp - 1e-12,
            "case {case}: improvement lowered the minimum RSI ({mi} < {mp})"
        );
        for me in 0..n {
            assert!(
                best_move(&inst, &di.partition, me).is_none(),
                "case {case}: agent {me} still has an improving move"
            );
        }
        if opt >= 1.0 {
            assert!(
                mi >= 1.0 - 1e-12,
                "case {case}: RSI {mi} < 1 although the optimum is {opt}"
            );
        }
        sum_paper += mp / opt;
        sum_imp += mi / opt;
        cases += 1;
    }
    let (mp, mi) = (sum_paper / cases as f64, sum_imp / cases as f64);
    println!("mean ratio to the optimum: paper {mp:.4}, improved {mi:.4}");
    assert!(
        mi >= 0.95,
        "improved mean ratio {mi} is far below the optimum"
    );
}

/// MinGreedy's candidate is feasible and costs at most twice the exact MinKP optimum.
#[test]
fn min_greedy_is_feasible_and_within_factor_two() {
    let mut r = rng(2);
    for case in 0..2000 {
        let n = r.random_range(1..=12);
        let items: Vec<Item> = (0..n)
            .map(|_| Item {
                value: r.random_range(0.1..3.0),
                cost: r.random_range(0.01..2.0),
            })
            .collect();
        let total: f64 = items.iter().map(|i| i.value).sum();
        let req = r.random_range(0.1..total * 1.2);
        let greedy = min_greedy(&items, req);
        match exact_minkp(&items, req) {
            Some((opt, _)) => {
                assert!(greedy.covers, "case {case}");
                let v: f64 = greedy.items.iter().map(|&k| items[k].value).sum();
                let c: f64 = greedy.items.iter().map(|&k| items[k].cost).sum();
                assert!(
                    v >= req,
                    "case {case}: greedy selection {v} < requirement {req}"
                );
                assert!((c - greedy.cost).abs() < 1e-9);
                assert!(
                    c <= 2.0 * opt + 1e-9,
                    "case {case}: greedy {c} > 2 × optimum {opt}"
                );
            }
            None => {
                assert!(
                    !greedy.covers,
                    "case {case}: greedy claims a cover where none exists"
                );
                assert_eq!(greedy.items.len(), n);
            }
        }
    }
}

/// Under Assumptions 6–7 (w̃_im = η_m w̄_ij, η decreasing with distance) the sort of
/// Proposition 4 reaches the optimum of the assignment problem.
#[test]
fn sorting_equals_exact_assignment_under_assumptions() {
    let mut r = rng(3);
    for case in 0..300 {
        let n = r.random_range(1..=9);
        let m = r.random_range(n..=n + 4);
        let w_bar: Vec<f64> = (0..n).map(|_| r.random_range(0.1..2.0)).collect();
        let eta: Vec<f64> = (0..m).map(|_| r.random_range(0.2..1.0)).collect();
        let weights: Vec<Vec<f64>> = w_bar
            .iter()
            .map(|w| eta.iter().map(|e| e * w).collect())
            .collect();
        let keyed: Vec<(usize, f64)> = w_bar.iter().copied().enumerate().collect();
        let sorted = by_sorting(&keyed, &eta);
        let mut seen = sorted.clone();
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(seen.len(), n, "case {case}: positions not distinct");
        let best = exact(&weights);
        let (a, b) = (total(&weights, &sorted), total(&weights, &best));
        assert!(
            (a - b).abs() <= 1e-9 * b.abs().max(1.0),
            "case {case}: sort {a} vs exact {b}"
        );
    }
}

/// Leximin comparison is a strict order on distinct sorted vectors.
#[test]
fn leximin_orders_by_the_sorted_vector() {
    assert_eq!(leximin_cmp(&[1.0, 3.0], &[2.0, 1.5]), Ordering::Less);
    assert_eq!(leximin_cmp(&[2.0, 1.6], &[1.5, 5.0]), Ordering::Greater);
    assert_eq!(leximin_cmp(&[2.0, 1.0], &[1.0, 2.0]), Ordering::Equal);
    assert_eq!(leximin_cmp(&[1.0, 1.0], &[1.0, 1.1]), Ordering::Less);
}
