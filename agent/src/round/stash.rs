//! Frames of rounds an agent has not reached yet, kept (decoded) for the round they belong
//! to, bounded in count and bytes ([`super::life`]).

use std::collections::VecDeque;

use protocol::{AgentId, Body, RoundTag};

/// The most bytes (as encoded on the wire) the stash of frames of later rounds holds.
pub const STASH_BYTES: usize = 64 << 20;

/// Decoded frames of rounds the agent has not reached yet, for the round they belong to.
/// Bounded in count and in bytes (as they came on the wire): beyond either the oldest are
/// dropped.
#[derive(Debug, Default)]
pub(super) struct Stash {
    frames: VecDeque<(RoundTag, AgentId, Body, usize)>,
    cap: usize,
    pub(super) bytes: usize,
}

impl Stash {
    /// An empty stash of at most `cap` frames.
    pub(super) fn new(cap: usize) -> Stash {
        Stash {
            cap,
            ..Stash::default()
        }
    }

    /// Keeps a frame of `size` wire bytes; returns how many older ones it dropped.
    pub(super) fn keep(&mut self, tag: RoundTag, from: AgentId, body: Body, size: usize) -> u64 {
        let mut dropped = 0;
        while !self.frames.is_empty()
            && (self.frames.len() >= self.cap.max(1) || self.bytes + size > STASH_BYTES)
        {
            if let Some((_, _, _, s)) = self.frames.pop_front() {
                self.bytes -= s;
                dropped += 1;
            }
        }
        self.bytes += size;
        self.frames.push_back((tag, from, body, size));
        dropped
    }

    /// Takes the frames of round `tag` and forgets those of earlier rounds.
    pub(super) fn take(&mut self, tag: RoundTag) -> Vec<(AgentId, Body)> {
        let (now, later): (Vec<_>, Vec<_>) = std::mem::take(&mut self.frames)
            .into_iter()
            .filter(|(t, _, _, _)| *t >= tag)
            .partition(|(t, _, _, _)| *t == tag);
        self.frames = later.into();
        self.bytes = self.frames.iter().map(|f| f.3).sum();
        now.into_iter().map(|(_, from, b, _)| (from, b)).collect()
    }
}
