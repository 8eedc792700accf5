//! The in-process driver: every agent's state machine in one process, with seeded message
//! delivery (delay, hence order; loss), a communication graph, simulated time, and
//! optional encoding of every message through the wire codec.
//!
//! This is one of the two thin drivers of the sans-IO cores (the other is the Zenoh process
//! driver, crate `swarm-agent-net`). It owns the clock: the cores only see the `now` it passes them. It measures the
//! CPU time spent inside each node (the cores never read a clock themselves). The nodes
//! with work at one simulated instant run on rayon's threads, with the same outcome as on
//! one ([`run`]).

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::node::{Micros, Node, STAGES};
use protocol::{AgentId, Body, MissionId};

/// Who hears whom: `Complete`, or directed out-neighbour lists (by node index).
#[derive(Debug, Clone, PartialEq)]
pub enum Topology {
    Complete,
    Directed(Vec<Vec<usize>>),
}

impl Topology {
    /// Undirected graph of nodes within `radius` of each other.
    pub fn by_radius(points: &[[f64; 2]], radius: f64) -> Topology {
        let n = points.len();
        let mut out = vec![Vec::new(); n];
        for i in 0..n {
            for j in 0..n {
                if i != j && crate::geometry::dist(points[i], points[j]) <= radius {
                    out[i].push(j);
                }
            }
        }
        Topology::Directed(out)
    }

    /// The nodes `i` broadcasts to, in index order.
    pub fn out_neighbours(&self, n: usize, i: usize) -> Box<dyn Iterator<Item = usize> + '_> {
        match self {
            Topology::Complete => Box::new((0..n).filter(move |&j| j != i)),
            Topology::Directed(o) => Box::new(o[i].iter().copied()),
        }
    }

    pub fn out_degree(&self, n: usize, i: usize) -> usize {
        match self {
            Topology::Complete => n.saturating_sub(1),
            Topology::Directed(o) => o[i].len(),
        }
    }

    /// True when every node reaches every other one along directed edges.
    pub fn strongly_connected(&self, n: usize) -> bool {
        let Topology::Directed(out) = self else {
            return true;
        };
        if n == 0 {
            return true;
        }
        let reach = |adj: &Vec<Vec<usize>>| {
            let mut seen = vec![false; n];
            let mut stack = vec![0];
            seen[0] = true;
            while let Some(u) = stack.pop() {
                for &v in &adj[u] {
                    if !seen[v] {
                        seen[v] = true;
                        stack.push(v);
                    }
                }
            }
            seen.iter().all(|&s| s)
        };
        let mut rev = vec![Vec::new(); n];
        for (u, vs) in out.iter().enumerate() {
            for &v in vs {
                rev[v].push(u);
            }
        }
        reach(out) && reach(&rev)
    }
}

/// Seeded message delivery.
#[derive(Debug, Clone, PartialEq)]
pub struct Network {
    /// Delay of each delivery, drawn uniformly from this inclusive range (µs). A range of
    /// width zero with no loss and no codec delivers a broadcast to all neighbours at once.
    pub delay_us: (u64, u64),
    /// Probability that one delivery is lost.
    pub loss: f64,
    pub seed: u64,
    /// Encode every message with the wire codec and decode it at each receiver.
    pub codec: bool,
    pub mission: MissionId,
    /// Probability, per broadcast, that a foreign garbage frame is delivered to a random
    /// node as well (random bytes, another mission or version, a non-member sender). Drawn
    /// from its own generator so that the rest of the run is unchanged.
    pub garbage: f64,
}

impl Network {
    /// Fixed 1 ms delay, no loss: synchronous rounds.
    pub fn ideal(mission: MissionId, seed: u64) -> Network {
        Network {
            delay_us: (1000, 1000),
            loss: 0.0,
            seed,
            codec: false,
            mission,
            garbage: 0.0,
        }
    }
}

/// What a run did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Report {
    /// Simulated time at the end, µs.
    pub end_us: u64,
    pub broadcasts: u64,
    pub deliveries: u64,
    pub lost: u64,
    /// Encoded bytes sent (only with `codec`).
    pub bytes: u64,
    /// Garbage frames delivered.
    pub garbage: u64,
    /// CPU time spent inside each node, ns, by the stage it was in ([`Node::stage`]).
    pub stage_ns: Vec<[u64; STAGES]>,
    /// Every node reported done before the limits.
    pub finished: bool,
    pub events: u64,
}

impl Report {
    /// CPU time spent inside each node over all stages, ns.
    pub fn compute_ns(&self) -> Vec<u64> {
        self.stage_ns.iter().map(|s| s.iter().sum()).collect()
    }
}

enum Payload {
    One {
        to: usize,
        from: usize,
        msg: Body,
    },
    Bytes {
        to: usize,
        bytes: std::sync::Arc<Vec<u8>>,
        /// A garbage frame of the test harness.
        junk: bool,
    },
    All {
        from: usize,
        msg: Body,
    },
    Timer {
        node: usize,
    },
}

/// Runs the nodes until all are done, or simulated time passes `limit_us`, or
/// `max_events` events were processed.
///
/// Events are taken one simulated instant at a time: every event of the instant goes, in
/// queue order, to its node's list; the nodes with work then run their lists (each its own,
/// in order) on rayon's threads, and are flushed; what they send is queued node by node in
/// index order. A node sees exactly the inputs, in exactly the order, of a run on one thread
/// (`RAYON_NUM_THREADS=1`), and every draw of the delivery generators is made in the same
/// order: the run is the same for any number of threads, bit for bit, but for the CPU times
/// measured.
pub fn run<N: Node + Send>(
    nodes: &mut [N],
    topo: &Topology,
    net: &Network,
    limit_us: u64,
    max_events: u64,
) -> Report {
    let n = nodes.len();
    let ids: Vec<AgentId> = nodes.iter().map(|x| x.id()).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(net.seed);
    let mut junk_rng = ChaCha8Rng::seed_from_u64(net.seed ^ 0x6a09_e667_f3bc_c909);
    // Events ordered by (time, sequence); payloads live in a slab indexed by the third field.
    let mut heap: BinaryHeap<Reverse<(u64, u64, usize)>> = BinaryHeap::new();
    let mut payloads: Slab = Slab::default();
    let mut seq = 0u64;
    // Time of each node's earliest timer event still in the heap.
    let mut timer_at: Vec<Option<u64>> = vec![None; n];
    let mut report = Report {
        stage_ns: vec![[0; STAGES]; n],
        ..Report::default()
    };
    let batch = net.delay_us.0 == net.delay_us.1 && net.loss == 0.0 && !net.codec;
    let mut done = vec![false; n];
    let mut n_done = 0usize;
    // Per node: the instant's work, and what its flush gave; the nodes with work, in index
    // order once sorted.
    let mut work: Vec<Vec<Item>> = (0..n).map(|_| Vec::new()).collect();
    let mut flushed: Vec<Flushed> = (0..n).map(|_| Flushed::default()).collect();
    let mut busy: Vec<usize> = Vec::new();
    let mut mark = vec![false; n];
    // Charges `ns` of CPU time to node `i` in stage `st`.
    let charge = |report: &mut Report, i: usize, st: usize, ns: u64| {
        report.stage_ns[i][st.min(STAGES - 1)] += ns;
    };

    let mut push = |heap: &mut BinaryHeap<Reverse<(u64, u64, usize)>>,
                    payloads: &mut Slab,
                    at: u64,
                    p: Payload| {
        seq += 1;
        heap.push(Reverse((at, seq, payloads.insert(p))));
    };

    // Queues what the flushed nodes (`busy`, sorted) sent, node by node in index order, and
    // (re)arms their timers.
    macro_rules! queue {
        ($now:expr) => {{
            let now = $now;
            for &i in &busy {
                let f = &mut flushed[i];
                report.stage_ns[i][f.stage] += f.ns;
                for msg in f.sent.drain(..) {
                    report.broadcasts += 1;
                    if net.garbage > 0.0 && junk_rng.random::<f64>() < net.garbage {
                        let to = junk_rng.random_range(0..n);
                        let bytes = garbage_frame(&mut junk_rng, net.mission, &msg);
                        push(
                            &mut heap,
                            &mut payloads,
                            now + net.delay_us.0,
                            Payload::Bytes {
                                to,
                                bytes: std::sync::Arc::new(bytes),
                                junk: true,
                            },
                        );
                    }
                    if batch {
                        report.deliveries += topo.out_degree(n, i) as u64;
                        push(
                            &mut heap,
                            &mut payloads,
                            now + net.delay_us.0,
                            Payload::All { from: i, msg },
                        );
                        continue;
                    }
                    let bytes = net
                        .codec
                        .then(|| std::sync::Arc::new(protocol::encode(net.mission, ids[i], &msg)));
                    for j in topo.out_neighbours(n, i) {
                        if net.loss > 0.0 && rng.random::<f64>() < net.loss {
                            report.lost += 1;
                            continue;
                        }
                        let d = if net.delay_us.0 == net.delay_us.1 {
                            net.delay_us.0
                        } else {
                            rng.random_range(net.delay_us.0..=net.delay_us.1)
                        };
                        report.deliveries += 1;
                        match &bytes {
                            Some(b) => {
                                report.bytes += b.len() as u64;
                                push(
                                    &mut heap,
                                    &mut payloads,
                                    now + d,
                                    Payload::Bytes {
                                        to: j,
                                        bytes: b.clone(),
                                        junk: false,
                                    },
                                );
                            }
                            None => push(
                                &mut heap,
                                &mut payloads,
                                now + d,
                                Payload::One {
                                    to: j,
                                    from: i,
                                    msg: msg.clone(),
                                },
                            ),
                        }
                    }
                }
                // One timer event per node at a time: a later deadline waits for the
                // earlier event, which re-arms it.
                if let Some(t) = f.timeout {
                    let t = t.max(now);
                    if timer_at[i].is_none_or(|s| t < s) {
                        timer_at[i] = Some(t);
                        push(&mut heap, &mut payloads, t, Payload::Timer { node: i });
                    }
                }
                if !done[i] && f.done {
                    done[i] = true;
                    n_done += 1;
                }
            }
        }};
    }

    nodes
        .par_iter_mut()
        .zip(flushed.par_iter_mut())
        .for_each(|(node, f)| flush_one(node, f, 0));
    busy.extend(0..n);
    queue!(0);
    let mut now = 0;
    let mut instant: Vec<Payload> = Vec::new();
    while n_done < n {
        let Some(Reverse((at, _, first))) = heap.pop() else {
            break;
        };
        if at > limit_us || report.events >= max_events {
            break;
        }
        now = at;
        // Every event of the instant, in queue order (a timer only if it is still its node's).
        instant.clear();
        let mut next = Some(first);
        while let Some(s) = next {
            report.events += 1;
            if let Some(p) = payloads.remove(s) {
                match &p {
                    Payload::Timer { node } if timer_at[*node] == Some(at) => {
                        timer_at[*node] = None;
                        instant.push(p);
                    }
                    Payload::Timer { .. } => {}
                    _ => instant.push(p),
                }
            }
            next = match heap.peek() {
                Some(Reverse((t, _, s))) if *t == now => {
                    let s = *s;
                    heap.pop();
                    Some(s)
                }
                _ => None,
            };
        }
        busy.clear();
        // Several events of nodes past coalition formation (plans to solve, positions to
        // take): the nodes run on rayon's threads. Otherwise (cheap merges, one timer) here,
        // one event after another, timed as the stage-0 receivers of a broadcast need (one
        // clock read for all of them): going through per-node lists and timing each node
        // made coalition formation 13–25 % slower in `bench speed`.
        let heavy = instant.len() > 1
            && instant.iter().any(|p| {
                let i = match p {
                    Payload::One { to, .. } | Payload::Bytes { to, .. } => *to,
                    Payload::All { from, .. } => *from,
                    Payload::Timer { node } => *node,
                };
                nodes[i].stage() > 0
            });
        if heavy {
            // Each node's events, in order, to its list.
            for (k, p) in instant.iter().enumerate() {
                let mut add = |i: usize, item: Item| {
                    if work[i].is_empty() {
                        busy.push(i);
                    }
                    work[i].push(item);
                };
                match p {
                    Payload::One { to, from, .. } => add(
                        *to,
                        Item::Message {
                            from: *from,
                            payload: k,
                        },
                    ),
                    Payload::Bytes { to, junk, .. } => {
                        report.garbage += u64::from(*junk);
                        add(*to, Item::Bytes { payload: k });
                    }
                    Payload::All { from, .. } => {
                        for j in topo.out_neighbours(n, *from) {
                            add(
                                j,
                                Item::Message {
                                    from: *from,
                                    payload: k,
                                },
                            );
                        }
                    }
                    Payload::Timer { node } => add(*node, Item::Timer),
                }
            }
            busy.sort_unstable();
            let mut slots: Vec<Slot<'_, N>> = nodes
                .iter_mut()
                .zip(work.iter_mut())
                .zip(flushed.iter_mut())
                .zip(report.stage_ns.iter_mut())
                .filter(|(((_, w), _), _)| !w.is_empty())
                .collect();
            slots.par_iter_mut().for_each(|(((node, w), f), ns)| {
                handle_items(*node, w, &instant, &ids, now, ns);
                w.clear();
                flush_one(*node, f, now);
            });
        } else {
            let mut touch = |i: usize, busy: &mut Vec<usize>| {
                if !mark[i] {
                    mark[i] = true;
                    busy.push(i);
                }
            };
            for (k, p) in instant.iter().enumerate() {
                // One event of one node, timed as a node's list is.
                let (i, item) = match p {
                    Payload::One { to, from, .. } => (
                        *to,
                        Item::Message {
                            from: *from,
                            payload: k,
                        },
                    ),
                    Payload::Bytes { to, junk, .. } => {
                        report.garbage += u64::from(*junk);
                        (*to, Item::Bytes { payload: k })
                    }
                    // Flushing re-arms the timer for a later deadline.
                    Payload::Timer { node } => (*node, Item::Timer),
                    Payload::All { from, msg } => {
                        // Receivers past stage 0 are timed one by one (a message can
                        // trigger an SCP solve); the stage-0 ones (O(1) merges, the bulk of
                        // the deliveries) share the rest of the batch's time evenly, which
                        // spares two clock reads per delivery.
                        let batch_t0 = Instant::now();
                        let (mut timed_ns, mut cheap) = (0u64, Vec::new());
                        for j in topo.out_neighbours(n, *from) {
                            let st = nodes[j].stage();
                            if st == 0 {
                                nodes[j].handle_message(Micros(now), ids[*from], msg);
                                cheap.push(j);
                            } else {
                                let t0 = Instant::now();
                                nodes[j].handle_message(Micros(now), ids[*from], msg);
                                let ns = t0.elapsed().as_nanos() as u64;
                                timed_ns += ns;
                                charge(&mut report, j, st, ns);
                            }
                            touch(j, &mut busy);
                        }
                        let rest = (batch_t0.elapsed().as_nanos() as u64).saturating_sub(timed_ns);
                        let share = rest / cheap.len().max(1) as u64;
                        for j in cheap {
                            charge(&mut report, j, 0, share);
                        }
                        continue;
                    }
                };
                handle_items(
                    &mut nodes[i],
                    &[item],
                    &instant,
                    &ids,
                    now,
                    &mut report.stage_ns[i],
                );
                touch(i, &mut busy);
            }
            busy.sort_unstable();
            for &i in &busy {
                mark[i] = false;
                flush_one(&mut nodes[i], &mut flushed[i], now);
            }
        }
        queue!(now);
    }
    report.end_us = now;
    report.finished = n_done == n;
    report
}

/// How many threads [`run`] uses (rayon's; `RAYON_NUM_THREADS` sets it).
pub fn threads() -> usize {
    rayon::current_num_threads()
}

/// One node's part of an instant: the node, its events, its flush, its CPU times.
type Slot<'a, N> = (
    ((&'a mut N, &'a mut Vec<Item>), &'a mut Flushed),
    &'a mut [u64; STAGES],
);

/// One event of an instant for one node: a message or frame (by its index among the
/// instant's payloads, and the sender's node index), or its timer.
#[derive(Debug, Clone, Copy)]
enum Item {
    Message { from: usize, payload: usize },
    Bytes { payload: usize },
    Timer,
}

/// What a node's flush gave: the messages it sent, its next timeout, whether it is done,
/// and the CPU time of the flush (charged to `stage`).
#[derive(Default)]
struct Flushed {
    sent: Vec<Body>,
    timeout: Option<u64>,
    done: bool,
    stage: usize,
    ns: u64,
}

/// Runs one node's events of the instant, in order, charging the CPU time of each to the
/// stage the node was in when it came (a clock read only when the stage changes).
fn handle_items<N: Node>(
    node: &mut N,
    items: &[Item],
    instant: &[Payload],
    ids: &[AgentId],
    now: u64,
    stage_ns: &mut [u64; STAGES],
) {
    let mut stage = node.stage().min(STAGES - 1);
    let mut t0 = Instant::now();
    for item in items {
        let st = node.stage().min(STAGES - 1);
        if st != stage {
            let t = Instant::now();
            stage_ns[stage] += (t - t0).as_nanos() as u64;
            (stage, t0) = (st, t);
        }
        match *item {
            Item::Message { from, payload } => match &instant[payload] {
                Payload::One { msg, .. } | Payload::All { msg, .. } => {
                    node.handle_message(Micros(now), ids[from], msg)
                }
                _ => unreachable!("messages index messages"),
            },
            Item::Bytes { payload } => match &instant[payload] {
                Payload::Bytes { bytes, .. } => node.handle_bytes(Micros(now), bytes),
                _ => unreachable!("frames index frames"),
            },
            Item::Timer => {
                if node.poll_timeout().is_some_and(|t| t.0 <= now) {
                    node.handle_timeout(Micros(now));
                }
            }
        }
    }
    stage_ns[stage] += t0.elapsed().as_nanos() as u64;
}

/// Flushes one node: everything it has to send, its next timeout, whether it is done.
fn flush_one<N: Node>(node: &mut N, f: &mut Flushed, now: u64) {
    f.stage = node.stage().min(STAGES - 1);
    let t0 = Instant::now();
    while let Some(msg) = node.poll_transmit(Micros(now)) {
        f.sent.push(msg);
    }
    f.timeout = node.poll_timeout().map(|t| t.0);
    f.ns = t0.elapsed().as_nanos() as u64;
    f.done = node.is_done();
}

/// Payload storage of the event queue.
#[derive(Default)]
struct Slab {
    items: Vec<Option<Payload>>,
    free: Vec<usize>,
}

impl Slab {
    fn insert(&mut self, p: Payload) -> usize {
        match self.free.pop() {
            Some(k) => {
                self.items[k] = Some(p);
                k
            }
            None => {
                self.items.push(Some(p));
                self.items.len() - 1
            }
        }
    }
    fn remove(&mut self, k: usize) -> Option<Payload> {
        let p = self.items.get_mut(k)?.take();
        if p.is_some() {
            self.free.push(k);
        }
        p
    }
}

/// A frame no honest member sent: random bytes, a copy of `template` claiming another
/// mission, another version, or a sender that is not a member.
fn garbage_frame(rng: &mut ChaCha8Rng, mission: MissionId, template: &Body) -> Vec<u8> {
    match rng.random_range(0..4) {
        0 => {
            let len = rng.random_range(0..96);
            (0..len).map(|_| rng.random::<u8>()).collect()
        }
        1 => protocol::encode(mission ^ 0xffff, 0, template),
        2 => {
            let mut b = protocol::encode(mission, 0, template);
            b[0] ^= 0x5a;
            b
        }
        _ => protocol::encode(mission, AgentId::MAX - 1, template),
    }
}
