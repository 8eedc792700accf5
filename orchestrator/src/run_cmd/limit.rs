//! Rate limits on what the orchestrator answers: token buckets, as pure state machines on
//! a clock the caller passes in. The mission query is answered at most `burst` times at
//! once and `rate` times per second after that, per agent that names itself in the query
//! ([`protocol::keys::scenario_asker`]) and for all other askers together; a query beyond
//! is not answered (the agent asks again). A flood of anonymous queries, or of queries in
//! one agent's name, does not keep the other agents from their mission.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use protocol::AgentId;
use serde::Serialize;

/// A token bucket.
#[derive(Debug, Clone, PartialEq)]
pub struct Bucket {
    burst: f64,
    rate: f64,
    tokens: f64,
    last: Duration,
}

impl Bucket {
    /// Full, at time 0: `burst` requests at once, then `rate` per second.
    pub fn new(burst: f64, rate: f64) -> Bucket {
        Bucket {
            burst,
            rate,
            tokens: burst,
            last: Duration::ZERO,
        }
    }

    /// Whether a request at `now` (time since the bucket's start; an earlier time than the
    /// last counts as the last) may be answered; takes its token if so.
    pub fn take(&mut self, now: Duration) -> bool {
        if now > self.last {
            let refill = (now - self.last).as_secs_f64() * self.rate;
            self.tokens = (self.tokens + refill).min(self.burst);
            self.last = now;
        }
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

/// The buckets of the mission query.
#[derive(Debug, Clone, PartialEq)]
pub struct MissionQueries {
    agents: BTreeMap<AgentId, Bucket>,
    others: Bucket,
}

impl MissionQueries {
    /// Each of `agents` may ask 4 times at once and once a second; everyone else together
    /// 16 times at once and 4 times a second.
    pub fn new(agents: impl IntoIterator<Item = AgentId>) -> MissionQueries {
        MissionQueries {
            agents: agents
                .into_iter()
                .map(|id| (id, Bucket::new(4.0, 1.0)))
                .collect(),
            others: Bucket::new(16.0, 4.0),
        }
    }

    /// Whether a query at `now` whose asker names itself `asker` (the parameter's text, if
    /// any) is answered.
    pub fn take(&mut self, asker: Option<&str>, now: Duration) -> bool {
        let own = asker
            .and_then(|a| a.parse::<AgentId>().ok())
            .and_then(|id| self.agents.get_mut(&id));
        match own {
            Some(b) => b.take(now),
            None => self.others.take(now),
        }
    }
}

/// Mission queries answered and refused (run.json `mission_queries`).
#[derive(Debug, Default)]
pub struct Queries {
    answered: AtomicU64,
    refused: AtomicU64,
}

/// [`Queries`] as recorded.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct QueryCounts {
    pub answered: u64,
    pub refused: u64,
}

impl Queries {
    pub fn count(&self, answered: bool) {
        let c = if answered {
            &self.answered
        } else {
            &self.refused
        };
        c.fetch_add(1, Ordering::Relaxed);
    }

    pub fn counts(&self) -> QueryCounts {
        QueryCounts {
            answered: self.answered.load(Ordering::Relaxed),
            refused: self.refused.load(Ordering::Relaxed),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(t: u64) -> Duration {
        Duration::from_millis(t)
    }

    #[test]
    fn a_burst_then_the_rate() {
        let mut b = Bucket::new(3.0, 2.0);
        assert!((0..3).all(|_| b.take(ms(0))));
        assert!(!b.take(ms(0)));
        // Half a second gives one more token, not two.
        assert!(b.take(ms(500)));
        assert!(!b.take(ms(500)));
        // A long pause refills to the burst, no further.
        assert_eq!((0..10).filter(|_| b.take(ms(60_000))).count(), 3);
    }

    #[test]
    fn a_clock_that_goes_back_gives_nothing() {
        let mut b = Bucket::new(1.0, 1.0);
        assert!(b.take(ms(5_000)));
        assert!(!b.take(ms(1_000)));
        assert!(!b.take(ms(5_000)));
        assert!(b.take(ms(6_000)));
    }

    #[test]
    fn a_flood_in_one_name_or_none_leaves_the_others_their_answers() {
        let mut q = MissionQueries::new(0..50);
        let flood = |q: &mut MissionQueries, asker: Option<&str>, t| {
            (0..1000).filter(|_| q.take(asker, ms(t))).count()
        };
        assert_eq!(flood(&mut q, None, 0), 16);
        assert_eq!(flood(&mut q, Some("7"), 0), 4);
        assert_eq!(flood(&mut q, Some("not an id"), 0), 0);
        assert_eq!(flood(&mut q, Some("999"), 0), 0);
        // Every other agent is still answered, at once.
        assert!((0..50)
            .filter(|&i| i != 7)
            .all(|i| q.take(Some(&i.to_string()), ms(0))));
        // A second later: one more for agent 7, four more for the rest.
        assert_eq!(flood(&mut q, Some("7"), 1_000), 1);
        assert_eq!(flood(&mut q, None, 1_000), 4);
    }
}
