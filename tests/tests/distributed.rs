//! The coalition-formation state machines as one distributed system, in the in-process
//! driver.
//!
//! What is guaranteed (and tested here):
//! - Agreement: on any strongly connected graph, with any delays (hence any delivery order)
//!   and with losses repaired by retransmission, every agent ends with the same partition.
//! - Termination: Algorithm 1 with its guard ends on every instance.
//! - Soundness of the answer: Conditions 1 and 2 hold at the end (no useful agent is void;
//!   every RSI is at least the final nominal value), the improved answer is a local leximin
//!   optimum, and garbage on the network changes nothing.
//! - Determinism: the same seeds give the same partition, whatever the delays, the delivery
//!   order, the losses repaired by retransmission and the back-off slot (of the agents that
//!   want to move, only the first in each state's turn order evolves it; see
//!   `CoalitionAgent::my_turn`; the claims of those that wait only silence the members
//!   after them). This is what lets the agent processes and the in-process simulator
//!   agree.

use agent::coalition::improve::best_move;
use agent::mission::Instance;
use agent::node::Micros;
use agent::partition::{Slot, VOID};
use agent::sim::{Network, Topology};
use rand::Rng;
use swarm_tests::*;

fn jittery(seed: u64) -> Network {
    Network {
        delay_us: (200, 5000),
        loss: 0.0,
        seed,
        codec: false,
        mission: MISSION,
        garbage: 0.0,
    }
}

/// Condition 1 at the end: no agent that brings something to some task is left void.
fn assert_no_useful_agent_void(inst: &Instance, p: &[Slot], case: u64) {
    for (i, &slot) in p.iter().enumerate() {
        assert!(
            slot != VOID || !inst.useful(i),
            "case {case}: useful agent {i} left void"
        );
    }
}

#[test]
fn agreement_on_random_graphs_with_random_delivery() {
    let mut r = rng(10);
    for case in 0..40 {
        let n = r.random_range(5..=14);
        let t = r.random_range(2..=4);
        let inst = random_instance(&mut r, n, t);
        let p = r.random_range(0.0..0.4);
        let topo = random_strongly_connected(&mut r, n, p);
        assert!(topo.strongly_connected(n));
        // Odd cases use the back-off slots of `Config::slot_us`, even ones act at once.
        let mut cfg = config(true);
        cfg.slot_us = if case % 2 == 1 { 3000 } else { 0 };
        let out = run_instance(&inst, cfg, &topo, &jittery(case), case);
        assert!(out.report.finished, "case {case}: not finished");
        let d = out
            .agreed()
            .unwrap_or_else(|| panic!("case {case}: agents disagree"));
        assert_no_useful_agent_void(&inst, &d.partition, case);
        for i in 0..n {
            assert!(
                best_move(&inst, &d.partition, i).is_none(),
                "case {case}: agent {i} can still improve"
            );
        }
    }
}

#[test]
fn delivery_and_slots_do_not_change_the_outcome() {
    let mut r = rng(16);
    for case in 0..25 {
        let n = r.random_range(5..=14);
        let t = r.random_range(2..=4);
        let inst = random_instance(&mut r, n, t);
        let topo = random_strongly_connected(&mut r, n, 0.3);
        let ideal = Network {
            delay_us: (1000, 1000),
            ..jittery(case)
        };
        let mut outcomes = Vec::new();
        for (k, (slot, loss)) in [
            (0, 0.0),
            (3000, 0.0),
            (1000, 0.0),
            (0, 0.15),
            (3000, 0.15),
            (1000, 0.0),
        ]
        .into_iter()
        .enumerate()
        {
            let mut cfg = config(true);
            cfg.slot_us = slot;
            cfg.retransmit_us = (loss > 0.0).then_some(20_000);
            // Claims (the default) everywhere but in one variant with slots.
            cfg.claims = k != 2;
            let net = match k {
                0 => ideal.clone(),
                // Deliveries far slower than the slots (a loaded host): most members after
                // a mover learn from its claim that the state will not stand.
                5 => Network {
                    delay_us: (20_000, 60_000),
                    seed: case * 31 + k as u64,
                    ..jittery(case)
                },
                _ => Network {
                    loss,
                    seed: case * 31 + k as u64,
                    ..jittery(case)
                },
            };
            let out = run_instance(&inst, cfg, &topo, &net, case);
            assert!(out.report.finished, "case {case} variant {k}: not finished");
            if k == 5 {
                let claims: u64 = out.stats.iter().map(|s| s.claims).sum();
                assert!(claims > 0, "case {case}: nobody claimed a state");
            }
            let d = out
                .agreed()
                .unwrap_or_else(|| panic!("case {case} variant {k}: agents disagree"))
                .clone();
            outcomes.push(d.partition);
        }
        assert!(
            outcomes.iter().all(|p| *p == outcomes[0]),
            "case {case}: partitions differ between deliveries: {outcomes:?}"
        );
    }
}

/// Claims change messages only: with deliveries slower than the slots (a loaded host),
/// the same partition with claims as without, and fewer broadcasts with them.
#[test]
fn claims_save_broadcasts_and_change_nothing() {
    let mut r = rng(19);
    let (mut with, mut without) = (0u64, 0u64);
    for case in 0..6 {
        let n = r.random_range(60..=80);
        let inst = random_instance(&mut r, n, 3);
        let net = Network {
            delay_us: (10_000, 20_000),
            ..jittery(case)
        };
        let mut outcomes = Vec::new();
        for claims in [true, false] {
            let mut cfg = config(true);
            cfg.slot_us = 1_000;
            cfg.claims = claims;
            let out = run_instance(&inst, cfg, &Topology::Complete, &net, case);
            assert!(out.report.finished, "case {case}: not finished");
            let sent: u64 = out.stats.iter().map(|s| s.sent).sum();
            let claimed: u64 = out.stats.iter().map(|s| s.claims).sum();
            assert_eq!(claimed > 0, claims, "case {case}: claims {claimed}");
            if claims {
                with += sent;
            } else {
                without += sent;
            }
            let d = out
                .agreed()
                .unwrap_or_else(|| panic!("case {case}: agents disagree"));
            outcomes.push(d.partition.clone());
        }
        assert_eq!(
            outcomes[0], outcomes[1],
            "case {case}: claims changed the outcome"
        );
    }
    eprintln!("claims: {with} broadcasts against {without} without");
    assert!(
        with * 10 < without * 9,
        "claims saved less than a tenth: {with} broadcasts against {without}"
    );
}

#[test]
fn agreement_with_message_loss_and_retransmission() {
    let mut r = rng(11);
    for case in 0..15 {
        let n = r.random_range(5..=10);
        let t = r.random_range(2..=3);
        let inst = random_instance(&mut r, n, t);
        let topo = random_strongly_connected(&mut r, n, 0.3);
        let mut cfg = config(true);
        cfg.retransmit_us = Some(20_000);
        cfg.slot_us = if case % 2 == 1 { 3000 } else { 0 };
        let net = Network {
            loss: 0.2,
            ..jittery(case)
        };
        let out = run_instance(&inst, cfg, &topo, &net, case);
        assert!(out.report.lost > 0, "case {case}: the test lost nothing");
        assert!(
            out.report.finished,
            "case {case}: not finished under loss; states: {:#?}",
            out.states
        );
        assert!(
            out.agreed().is_some(),
            "case {case}: agents disagree under loss"
        );
    }
}

/// Algorithm 1 ends on every seed of a large suite, and the suite does exercise the guard
/// (as written, Alg. 1 need not end).
#[test]
fn algorithm1_ends_on_every_seed_and_the_guard_is_exercised() {
    let mut r = rng(12);
    let (mut guards, cases) = (0, 400);
    for case in 0..cases {
        let n = r.random_range(6..=15);
        let t = r.random_range(2..=3);
        let inst = random_instance(&mut r, n, t);
        let out = run_instance(
            &inst,
            config(false),
            &Topology::Complete,
            &Network::ideal(MISSION, case),
            case,
        );
        assert!(out.report.finished, "case {case}: Algorithm 1 did not end");
        let d = out
            .agreed()
            .unwrap_or_else(|| panic!("case {case}: disagreement"));
        if d.guard {
            guards += 1;
        }
        // Conditions 1 and 2 at the end.
        assert_no_useful_agent_void(&inst, &d.partition, case);
        assert!(
            inst.min_rsi(&d.partition) > 0.0,
            "case {case}: a task got nothing"
        );
    }
    println!("guard fired on {guards} of {cases} instances");
    assert!(guards > 0, "the suite never exercised the guard");
    assert!(
        guards < cases / 2,
        "the guard fired on {guards} of {cases}: Algorithm 1 itself rarely ends"
    );
}

/// Agents that bring nothing to some tasks (w̄_ij = 0: out of their reach late in a
/// mission), and instances in which nobody brings anything anywhere (J_LHR = 0, so
/// Algorithm 1 starts at β = 0): Algorithm 1 still ends with every agent agreeing, no
/// useful agent is void, and no agent sits in a coalition it brings nothing to. (A state
/// with β = 0 was once refused as malformed, and such a round never ended.)
#[test]
fn agents_that_bring_nothing_somewhere_or_anywhere_still_agree() {
    let mut r = rng(15);
    for case in 0..80 {
        let n = r.random_range(5..=12);
        let t = r.random_range(2..=4);
        let mut inst = random_instance(&mut r, n, t);
        let share = if case % 8 == 0 {
            1.0
        } else {
            r.random_range(0.1..0.7)
        };
        for w in inst.w.iter_mut() {
            if r.random_bool(share) {
                *w = 0.0;
            }
        }
        let mut cfg = config(true);
        cfg.slot_us = if case % 2 == 1 { 3000 } else { 0 };
        let out = run_instance(&inst, cfg, &Topology::Complete, &jittery(case), case);
        assert!(
            out.report.finished,
            "case {case}: not finished: {:?}",
            out.states
        );
        let d = out
            .agreed()
            .unwrap_or_else(|| panic!("case {case}: agents disagree"));
        assert_no_useful_agent_void(&inst, &d.partition, case);
        for (i, &slot) in d.partition.iter().enumerate() {
            if let Some(j) = agent::partition::slot_task(slot) {
                assert!(
                    inst.w(i, j) > 0.0,
                    "case {case}: agent {i} sits in task {j}, which it brings nothing to"
                );
            }
        }
        if share == 1.0 {
            assert!(d.partition.iter().all(|&x| x == VOID), "case {case}");
        }
    }
}

#[test]
fn same_seed_same_partition() {
    let mut r = rng(13);
    for case in 0..10 {
        let inst = random_instance(&mut r, 12, 3);
        let topo = random_strongly_connected(&mut r, 12, 0.2);
        let a = run_instance(&inst, config(true), &topo, &jittery(case), case);
        let b = run_instance(&inst, config(true), &topo, &jittery(case), case);
        assert_eq!(
            a.agreed().map(|d| d.partition.clone()),
            b.agreed().map(|d| d.partition.clone())
        );
        assert_eq!(a.report.deliveries, b.report.deliveries);
    }
}

/// Every message through the wire codec gives the same run as in-memory delivery, and
/// foreign garbage (random bytes, other mission, other version, non-members) is dropped
/// without changing anything.
#[test]
fn codec_and_garbage_do_not_change_the_outcome() {
    let mut r = rng(14);
    for case in 0..10 {
        let inst = random_instance(&mut r, 10, 3);
        let topo = random_strongly_connected(&mut r, 10, 0.3);
        let mut cfg = config(true);
        cfg.slot_us = if case % 2 == 1 { 3000 } else { 0 };
        let plain = run_instance(&inst, cfg, &topo, &jittery(case), case);
        let net = Network {
            codec: true,
            garbage: 0.5,
            ..jittery(case)
        };
        let coded = run_instance(&inst, cfg, &topo, &net, case);
        assert!(coded.report.garbage > 0);
        assert!(coded.report.bytes > 0);
        let dropped: u64 = coded.stats.iter().map(|s| s.dropped).sum();
        assert_eq!(
            dropped, coded.report.garbage,
            "case {case}: every garbage frame is dropped, nothing else"
        );
        assert_eq!(
            plain.agreed().map(|d| d.partition.clone()),
            coded.agreed().map(|d| d.partition.clone()),
            "case {case}"
        );
    }
}

/// Member `me` of `ids` in round `tag` of a two-task instance, with seed 7.
fn member(
    inst: &agent::mission::Instance,
    ids: &[u32],
    me: u32,
    tag: protocol::RoundTag,
) -> agent::coalition::CoalitionAgent {
    let i = me as usize;
    agent::coalition::CoalitionAgent::new(
        agent::coalition::RoundSetup {
            cfg: config(true),
            mission: MISSION,
            tag,
            members: ids,
            requirements: inst.r.clone(),
            initial: None,
        },
        agent::coalition::Joining {
            me,
            reaches_all: true,
            w: (0..2).map(|j| inst.w(i, j)).collect(),
            c: (0..2).map(|j| inst.c(i, j)).collect(),
            state: agent::mission::costs::AgentState {
                position: [0.0, 0.0],
                k_a: 0.0,
            },
            seed: 7,
        },
    )
    .unwrap()
}

/// Messages of another round (stale or early) and of non-members are counted and ignored.
#[test]
fn other_rounds_and_strangers_are_ignored() {
    use protocol::{Body, RoundTag};
    let mut r = rng(15);
    let inst = random_instance(&mut r, 4, 2);
    let ids = [0u32, 1, 2, 3];
    let make = |me: u32, tag: RoundTag| member(&inst, &ids, me, tag);
    let now = RoundTag { round: 2, epoch: 0 };
    let mut a = make(0, now);
    // A profile of agent 1 from round 1 and from another epoch of round 2.
    for tag in [
        RoundTag { round: 1, epoch: 0 },
        RoundTag { round: 2, epoch: 1 },
    ] {
        let mut old = make(1, tag);
        let msg = old.poll_transmit(Micros::ZERO).expect("profile");
        assert!(matches!(msg, Body::Profile(_)));
        a.handle_message(Micros::ZERO, 1, &msg);
    }
    assert_eq!(a.stats().other_round, 2);
    assert!(a.instance().is_none(), "a stale profile was taken");
    // A stranger's current-round profile.
    let mut b = make(1, now);
    let msg = b.poll_transmit(Micros::ZERO).unwrap();
    a.handle_message(Micros::ZERO, 99, &msg);
    assert_eq!(a.stats().dropped, 1);
    assert!(a.instance().is_none());
    // The member's own current-round profile counts.
    a.handle_message(Micros::ZERO, 1, &msg);
    assert!(a.instance().is_none(), "still missing agents 2 and 3");
}

/// A coalition state with an absurd evolution counter (which would win every D-MUTEX merge,
/// and overflow when counted on from) is refused and counted; one just within the bound is
/// taken.
#[test]
fn a_state_with_an_absurd_evolution_counter_is_refused() {
    use agent::coalition::MAX_EVOLUTIONS;
    use protocol::{bits, Body, Coalition, RoundTag, SearchState, Stage};
    let mut r = rng(16);
    let inst = random_instance(&mut r, 3, 2);
    let ids = [0u32, 1, 2];
    let tag = RoundTag { round: 0, epoch: 0 };
    let make = |me: u32| member(&inst, &ids, me, tag);
    let forged = |r: u32| {
        let mut satisfied = vec![0u64; bits::words(3)];
        for k in 0..3 {
            bits::set(&mut satisfied, k);
        }
        Body::Coalition(std::sync::Arc::new(Coalition {
            tag,
            r,
            s: u64::MAX,
            proposer: 1,
            stage: Stage::Game { iter: 0 },
            search: SearchState {
                nominal: 1.0,
                beta: 0.5,
                best: None,
            },
            partition: std::sync::Arc::new(vec![1, 1, 1]),
            satisfied,
        }))
    };
    let mut a = make(0);
    for me in [1, 2] {
        let msg = make(me).poll_transmit(Micros::ZERO).expect("profile");
        a.handle_message(Micros::ZERO, me, &msg);
    }
    assert!(a.instance().is_some());
    let before = a.stats().dropped;
    a.handle_message(Micros::ZERO, 1, &forged(u32::MAX));
    a.handle_message(Micros::ZERO, 1, &forged(MAX_EVOLUTIONS + 1));
    assert_eq!(a.stats().dropped, before + 2);
    assert_ne!(a.state().map(|s| s.r), Some(u32::MAX));
    a.handle_message(Micros::ZERO, 1, &forged(MAX_EVOLUTIONS));
    assert_eq!(
        a.state().map(|s| s.r),
        Some(MAX_EVOLUTIONS),
        "within the bound it is a state like any other"
    );
}
