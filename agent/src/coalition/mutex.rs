//! The distributed mutex of Algorithm 5 (D-MUTEX): of all partition states an agent holds or
//! receives, the one with the larger evolution counter r wins, then the larger random time
//! stamp s; we break the remaining tie by the proposer's id so the order is total.
//!
//! Two refinements the paper leaves implicit:
//! - Equal keys mean the same state (one proposer never makes two states with one r), so
//!   their `satisfied` vectors are merged (bitwise OR). Without it no agent could ever see
//!   every bit set.
//! - Commit rule: once an agent holds a state whose every `satisfied` bit is set, that state
//!   is the maximum in the whole system for good. Every agent adopted it at some moment;
//!   whatever an agent made before adopting it is dominated by it (keys only grow per
//!   agent), and nobody evolves from it (all were satisfied). So a state with every bit
//!   set is a safe point to act on, and the stage transitions of Algorithm 1 are taken only
//!   there.

use std::cmp::Ordering;

use protocol::Coalition;

/// The total order key (r, s, proposer) of Algorithm 5, line 3.
pub type Key = (u32, u64, u32);

/// The key of a state.
pub fn key(c: &Coalition) -> Key {
    (c.r, c.s, c.proposer)
}

/// Compares two states by the D-MUTEX order.
pub fn compare(a: &Coalition, b: &Coalition) -> Ordering {
    key(a).cmp(&key(b))
}

/// ORs `from` into `into`; returns whether `into` gained a bit.
pub fn merge_satisfied(into: &mut [u64], from: &[u64]) -> bool {
    let mut gained = false;
    for (a, b) in into.iter_mut().zip(from) {
        let n = *a | *b;
        gained |= n != *a;
        *a = n;
    }
    gained
}

/// A well-mixed 64-bit hash step (splitmix64), used for the derived time stamps of stage
/// transitions so that every agent derives the identical transition state.
pub fn mix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}
