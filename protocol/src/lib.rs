//! Wire protocol of swarm-decide: the messages agents and the orchestrator exchange, the
//! key expressions they are published on, and the codec.
//!
//! This crate is the single place for these facts. Every frame starts with a fixed header
//! (protocol version, mission id, sender) so that a receiver can reject a frame of another
//! version or mission before it tries to decode the body. Decoding never panics: any byte
//! string yields either a [`Frame`] or a [`DecodeError`].

use serde::{Deserialize, Serialize};

pub mod control;
pub mod keys;

/// Version of the wire format. Bump on any change of [`Body`] or of the header.
pub const PROTOCOL_VERSION: u16 = 7;

/// Size of the fixed header: version (u16 LE), mission (u64 LE), sender (u32 LE).
pub const HEADER_LEN: usize = 2 + 8 + 4;

/// Upper bound on a frame we accept (guards allocation on garbage input).
pub const MAX_FRAME_LEN: usize = 16 * 1024 * 1024;

/// Upper bound on any message on the network (a frame, a control or telemetry message, the
/// scenario, whose file is capped at the same 16 MiB), with room for the transport's own
/// headers: what every session is configured to reassemble at most.
pub const MAX_MESSAGE_LEN: usize = MAX_FRAME_LEN + (1 << 20);

/// Identifier of an agent, as given by the scenario (`agents[i].id`).
pub type AgentId = u32;

/// Identifier of a mission: derived from the scenario so that two missions on one network
/// do not mix.
pub type MissionId = u64;

/// Tag of one decision round (one pass of Algorithm 4, lines 3-12). `round` counts
/// replanning rounds; `epoch` counts restarts of a round after the set of live members
/// changed. Messages of another tag are stale (or early) and are not mixed into the state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct RoundTag {
    pub round: u32,
    pub epoch: u32,
}

/// One agent's abstracted costs and resources for every task (Eq. 17): what Assumption 5
/// says a neighbour can obtain. `w[j]` is w̄_ij and `c[j]` is c̄_ij, in the mission's units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Profile {
    pub tag: RoundTag,
    /// The agent the profile belongs to (the sender may be relaying it).
    pub owner: AgentId,
    /// True when the owner reaches every member directly, so nobody needs to relay it.
    pub reaches_all: bool,
    pub w: Vec<f64>,
    pub c: Vec<f64>,
    /// The owner's position (m) and k^A at the round's start: what its coalition needs for
    /// position allocation (Sec. 5) and its neighbours for K_i (Assumption 8).
    pub position: [f64; 2],
    pub k_a: f64,
}

/// Stage of the coalition-formation state, ordered as it proceeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Stage {
    /// Algorithm 2 running inside iteration `iter` of Algorithm 1.
    Game { iter: u32 },
    /// The max-min improvement phase after Algorithm 1 ended after `iterations`
    /// iterations; `guard` tells whether its termination guard fired. It searches the
    /// basic neighbourhood first, then the wide one from the basic optimum: `wide` is the
    /// evolution counter r at which that began.
    Improve {
        iterations: u32,
        guard: bool,
        wide: Option<u32>,
    },
}

/// State of Algorithm 1 (binary search on the nominal minimum RSI), carried in every
/// coalition message so that an agent that catches up adopts it whole.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SearchState {
    /// Nominal value of ᾱ_maxmin used by the current Algorithm 2 run.
    pub nominal: f64,
    /// Step β of the binary search (already halved for the current run).
    pub beta: f64,
    /// Best partition seen so far that met Condition 2, and its minimum RSI (the guard).
    pub best: Option<BestSeen>,
}

/// A partition that met Condition 2, kept for the termination guard of Algorithm 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BestSeen {
    pub min_rsi: f64,
    pub partition: std::sync::Arc<Vec<u16>>,
}

/// The message of Algorithm 2, line 19: M^i = {r^i, s^i, Π^i, satisfied^i}, plus the
/// stage and binary-search state it belongs to.
///
/// `partition[k]` is the coalition of the k-th member (members sorted by id): 0 is the void
/// coalition S_0, j + 1 is task j. `satisfied` is a bit set over members.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Coalition {
    pub tag: RoundTag,
    /// Evolution counter r (monotone over the whole round).
    pub r: u32,
    /// Random time stamp s of the last evolution.
    pub s: u64,
    /// Member that made the last evolution (ties of (r, s) are broken by it).
    pub proposer: AgentId,
    pub stage: Stage,
    pub search: SearchState,
    /// Shared (`Arc`) so that merging `satisfied` bits into a received state does not copy
    /// the partition.
    pub partition: std::sync::Arc<Vec<u16>>,
    pub satisfied: Vec<u64>,
}

/// The sender wants to evolve the coalition state of key (r, s, proposer) and waits for its
/// turn on it: the state is not the round's outcome, so members after the sender in the
/// state's turn order need not broadcast that they stay on it (they never evaluate it). Only
/// a shortcut: the state a receiver ends with does not depend on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Claim {
    pub tag: RoundTag,
    pub r: u32,
    pub s: u64,
    pub proposer: AgentId,
}

impl Claim {
    /// The claim of `state`.
    pub fn of(state: &Coalition) -> Claim {
        Claim {
            tag: state.tag,
            r: state.r,
            s: state.s,
            proposer: state.proposer,
        }
    }
}

/// Asks neighbours to re-send the profiles of the members whose bits are set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProfileRequest {
    pub tag: RoundTag,
    pub missing: Vec<u64>,
}

/// One agent's plan after an iteration of Algorithm 3: the safe part of its plan (the
/// horizon's states, the last at rest), which its neighbours build their corridors from
/// (Eq. 37).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Nominal {
    /// The replanning round (`round`) and its restart after failures (`epoch`).
    pub tag: RoundTag,
    /// Iteration: 0 is the plan the agent flies now, continued.
    pub iter: u32,
    /// The sender will not change this plan again in this round.
    pub last: bool,
    /// This iteration moved no state of the horizon by ε_SCP or more.
    pub quiet: bool,
    /// The sender's goal in this round (where its plan ends at rest at t_f), m.
    pub goal: [f64; 2],
    /// Positions and velocities at the safe part's states (state 0 is the round's start),
    /// m and m/s.
    pub p: Vec<[f64; 2]>,
    pub v: Vec<[f64; 2]>,
}

/// The sender holds iteration `iter` of every member of its round that neighbours it (or
/// that member's last plan, when it stopped at or before `iter`). Rounds that gate their
/// iterations on it ([`Nominal`]s of iteration `iter` + 1 wait for it from every member
/// neighbour) bound what a member that is lost in the middle of a round may be flying by
/// what its neighbours hold of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Ready {
    pub tag: RoundTag,
    pub iter: u32,
}

/// Every message body on the wire.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Body {
    Profile(Profile),
    ProfileRequest(ProfileRequest),
    Coalition(std::sync::Arc<Coalition>),
    Nominal(std::sync::Arc<Nominal>),
    Claim(Claim),
    Ready(Ready),
}

impl Body {
    /// Whether every number the body carries is finite (NaN and ±∞ never reach a core).
    pub fn is_finite(&self) -> bool {
        let all = |v: &[f64]| v.iter().all(|x| x.is_finite());
        let points = |v: &[[f64; 2]]| v.iter().flatten().all(|x| x.is_finite());
        match self {
            Body::Profile(p) => all(&p.w) && all(&p.c) && all(&p.position) && p.k_a.is_finite(),
            Body::ProfileRequest(_) => true,
            Body::Coalition(c) => {
                c.search.nominal.is_finite()
                    && c.search.beta.is_finite()
                    && c.search.best.as_ref().is_none_or(|b| b.min_rsi.is_finite())
            }
            Body::Nominal(n) => all(&n.goal) && points(&n.p) && points(&n.v),
            Body::Claim(_) | Body::Ready(_) => true,
        }
    }

    /// The round the message belongs to.
    pub fn tag(&self) -> RoundTag {
        match self {
            Body::Profile(p) => p.tag,
            Body::ProfileRequest(r) => r.tag,
            Body::Coalition(c) => c.tag,
            Body::Nominal(n) => n.tag,
            Body::Claim(c) => c.tag,
            Body::Ready(r) => r.tag,
        }
    }
}

/// A decoded frame: header plus body.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub mission: MissionId,
    pub from: AgentId,
    pub body: Body,
}

/// Why a byte string is not a frame for us.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("frame of {0} bytes is shorter than the {HEADER_LEN}-byte header")]
    Truncated(usize),
    #[error("frame of {0} bytes exceeds the limit of {MAX_FRAME_LEN}")]
    TooLarge(usize),
    #[error("protocol version {got}, expected {PROTOCOL_VERSION}")]
    Version { got: u16 },
    #[error("frame of mission {got:#x}, expected {want:#x}")]
    Mission { got: MissionId, want: MissionId },
    #[error("malformed body: {0}")]
    Malformed(String),
    #[error("the body carries a number that is not finite")]
    NonFinite,
}

/// Encodes a frame. Fails only if serialisation itself fails (it does not for these types).
pub fn encode(mission: MissionId, from: AgentId, body: &Body) -> Vec<u8> {
    let mut out = Vec::with_capacity(64);
    out.extend_from_slice(&PROTOCOL_VERSION.to_le_bytes());
    out.extend_from_slice(&mission.to_le_bytes());
    out.extend_from_slice(&from.to_le_bytes());
    // postcard only fails on writer errors or unsupported types; a Vec writer has neither.
    let body = postcard::to_allocvec(body).unwrap_or_default();
    out.extend_from_slice(&body);
    out
}

/// Decodes a frame and checks it belongs to `mission`.
pub fn decode(bytes: &[u8], mission: MissionId) -> Result<Frame, DecodeError> {
    let frame = decode_any_mission(bytes)?;
    if frame.mission != mission {
        return Err(DecodeError::Mission {
            got: frame.mission,
            want: mission,
        });
    }
    Ok(frame)
}

/// Decodes a frame of any mission (for tools that watch a network).
pub fn decode_any_mission(bytes: &[u8]) -> Result<Frame, DecodeError> {
    if bytes.len() < HEADER_LEN {
        return Err(DecodeError::Truncated(bytes.len()));
    }
    if bytes.len() > MAX_FRAME_LEN {
        return Err(DecodeError::TooLarge(bytes.len()));
    }
    let version = u16::from_le_bytes([bytes[0], bytes[1]]);
    if version != PROTOCOL_VERSION {
        return Err(DecodeError::Version { got: version });
    }
    let mut m = [0u8; 8];
    m.copy_from_slice(&bytes[2..10]);
    let mission = u64::from_le_bytes(m);
    let mut f = [0u8; 4];
    f.copy_from_slice(&bytes[10..14]);
    let from = u32::from_le_bytes(f);
    let (body, rest) = postcard::take_from_bytes::<Body>(&bytes[HEADER_LEN..])
        .map_err(|e| DecodeError::Malformed(e.to_string()))?;
    if !rest.is_empty() {
        return Err(DecodeError::Malformed(format!(
            "{} trailing bytes after the body",
            rest.len()
        )));
    }
    if !body.is_finite() {
        return Err(DecodeError::NonFinite);
    }
    Ok(Frame {
        mission,
        from,
        body,
    })
}

/// Bit-set helpers over member indices (used for `satisfied` and `missing`).
pub mod bits {
    /// Number of u64 words for `n` bits.
    pub fn words(n: usize) -> usize {
        n.div_ceil(64)
    }
    pub fn get(set: &[u64], i: usize) -> bool {
        set.get(i / 64).is_some_and(|w| w >> (i % 64) & 1 == 1)
    }
    pub fn set(set: &mut [u64], i: usize) {
        if let Some(w) = set.get_mut(i / 64) {
            *w |= 1 << (i % 64);
        }
    }
    /// True when the first `n` bits are all set.
    pub fn all(set: &[u64], n: usize) -> bool {
        let full = n / 64;
        if set.len() < n.div_ceil(64) || set[..full].iter().any(|w| *w != u64::MAX) {
            return false;
        }
        let rest = n % 64;
        rest == 0 || {
            let mask = (1u64 << rest) - 1;
            set[full] & mask == mask
        }
    }
    pub fn count(set: &[u64]) -> usize {
        set.iter().map(|w| w.count_ones() as usize).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Body {
        Body::Coalition(std::sync::Arc::new(Coalition {
            tag: RoundTag { round: 3, epoch: 1 },
            r: 17,
            s: 0xdead_beef,
            proposer: 4,
            stage: Stage::Game { iter: 2 },
            search: SearchState {
                nominal: 1.5,
                beta: 0.25,
                best: Some(BestSeen {
                    min_rsi: 1.2,
                    partition: std::sync::Arc::new(vec![1, 2, 0]),
                }),
            },
            partition: std::sync::Arc::new(vec![1, 2, 3]),
            satisfied: vec![0b101],
        }))
    }

    #[test]
    fn round_trip() {
        let bytes = encode(42, 7, &sample());
        let frame = decode(&bytes, 42).unwrap();
        assert_eq!(frame.from, 7);
        assert_eq!(frame.body, sample());
        let claim = Body::Claim(Claim {
            tag: RoundTag { round: 2, epoch: 0 },
            r: 9,
            s: u64::MAX,
            proposer: 3,
        });
        assert_eq!(decode(&encode(42, 7, &claim), 42).unwrap().body, claim);
    }

    #[test]
    fn non_finite_numbers_are_refused() {
        let nominal = |x: f64| {
            Body::Nominal(std::sync::Arc::new(Nominal {
                tag: RoundTag { round: 0, epoch: 0 },
                iter: 1,
                last: false,
                quiet: false,
                goal: [0.0, 0.0],
                p: vec![[0.0, 0.0], [x, 1.0]],
                v: vec![[0.0, 0.0], [0.0, 0.0]],
            }))
        };
        assert!(decode(&encode(1, 2, &nominal(3.0)), 1).is_ok());
        for x in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert_eq!(
                decode(&encode(1, 2, &nominal(x)), 1),
                Err(DecodeError::NonFinite)
            );
        }
        let mut c = match sample() {
            Body::Coalition(c) => (*c).clone(),
            _ => unreachable!(),
        };
        c.search.nominal = f64::NAN;
        let bytes = encode(1, 2, &Body::Coalition(std::sync::Arc::new(c)));
        assert_eq!(decode(&bytes, 1), Err(DecodeError::NonFinite));
    }

    #[test]
    fn other_mission_and_version_are_errors() {
        let mut bytes = encode(42, 7, &sample());
        assert_eq!(
            decode(&bytes, 43),
            Err(DecodeError::Mission { got: 42, want: 43 })
        );
        bytes[0] = 9;
        assert!(matches!(
            decode(&bytes, 42),
            Err(DecodeError::Version { got: 9 })
        ));
    }

    #[test]
    fn garbage_never_panics() {
        use std::hash::{BuildHasher, Hasher};
        let state = std::collections::hash_map::RandomState::new();
        let good = encode(1, 1, &sample());
        for n in 0..2000u64 {
            let mut h = state.build_hasher();
            h.write_u64(n);
            let x = h.finish();
            let len = (x % 200) as usize;
            let mut bytes: Vec<u8> = (0..len)
                .map(|k| (x.rotate_left(k as u32 % 64) >> 3) as u8)
                .collect();
            if n % 2 == 0 && bytes.len() >= HEADER_LEN {
                bytes[..HEADER_LEN].copy_from_slice(&good[..HEADER_LEN]);
            }
            let _ = decode(&bytes, 1);
        }
        // Every truncation of a valid frame is an error, not a panic.
        for cut in 0..good.len() {
            assert!(decode(&good[..cut], 1).is_err());
        }
    }

    #[test]
    fn bitsets() {
        let mut s = vec![0u64; bits::words(70)];
        for i in 0..70 {
            assert!(!bits::all(&s, 70));
            bits::set(&mut s, i);
        }
        assert!(bits::all(&s, 70));
        assert_eq!(bits::count(&s), 70);
        assert!(bits::get(&s, 69));
        assert!(!bits::get(&s, 70));
        assert!(bits::all(&[u64::MAX], 64));
        assert!(bits::all(&[], 0));
    }
}
