//! Path planning (Sec. 6): MPC with sequential convex programming (Algorithm 3) in a linear
//! safe corridor, so that every plan an agent may fly is collision-free by construction.
//!
//! # The guarantee
//!
//! Let the scenario pass validation ([`crate::mission::Scenario::validate`]). Then at every
//! moment of a mission every live agent holds a plan that it can fly as it is — within
//! ‖u‖ ≤ U_max and ‖v‖ ≤ V_max (Eq. 56–57), ending at rest and hovering there for ever
//! after — and the plans that may be flown at the same time keep every pair of agents at
//! least r_col apart and every agent outside every obstacle (Eq. 54–55), **in continuous
//! time**: on the true motion p + v·τ + ½u·τ² between samples. This holds after every SCP
//! iteration of every agent, whatever the order in which messages arrive, when agents fail,
//! when a round's deadline cuts planning short, and when the iteration bound stops an agent
//! early.
//! (Up to floating-point rounding of the arithmetic below, about 1e-12 m.)
//!
//! It does not promise that every agent reaches its goal by t_f: that is liveness, measured
//! rather than proved (see *Liveness* below), and an agent that does not park is reported
//! with the reason.
//!
//! # Definitions
//!
//! A round plans from t₀ on a grid of fine steps of length h = Δt over the horizon T_H and
//! coarse steps beyond it to t_f ([`grid`]). An agent's [`plan::Plan`] has a **main** branch
//! to t_f and a **safe part** on the fine steps: the main branch up to the stop point b,
//! then a braking branch that is at rest by t₀ + T_H, then hovering for ever ([`plan`]).
//! The main branch beyond b (out to t_f, on 10 s steps) is only guidance: nothing is flown
//! from it before a later round has made it part of a safe part. What may be flown is
//! always a safe part, and only its first window (the next Δ_replan seconds, which end before
//! b: validation checks Δ_replan + braking time ≤ T_H).
//!
//! Two geometric facts carry everything ([`hull`]). Within a step of length h with constant
//! control, an agent's motion leaves the chord between the step's end points by at most
//! U_max·h²/8 (its **bow**), and the relative motion of two agents leaves the chord of their
//! relative positions by at most U_max·h²/4 (their controls differ by at most 2·U_max).
//!
//! **The invariant**, over the set 𝒮 of plans that may be flown together (one per live
//! agent):
//! 1. each plan is dynamically feasible (Eq. 51 exactly, Eq. 56–57), starts at its agent's
//!    state and its safe part ends at rest by t₀ + T_H;
//! 2. for every pair and every fine step k of the safe parts, the chord of the relative
//!    positions Δ_k → Δ_{k+1} keeps at least r_col + U_max·h²/4 from the origin
//!    ([`corridor::pair_margin`] ≥ 0);
//! 3. for every agent, step and obstacle (o, R), the step's chord keeps at least
//!    R + U_max·h²/8 from o ([`corridor::obstacle_margin`] ≥ 0).
//!
//! By the two facts, 2 and 3 give r_col and R in continuous time on every fine step; after
//! the horizon every safe part hovers where its last step ended, and the last step's end
//! points satisfy 2 and 3, so the hover keeps them too. So the invariant implies the
//! guarantee.
//!
//! # Why every update keeps it
//!
//! **(a) The mission's first round.** Every agent's start plan is braking at U_max to rest
//! where it is ([`plan::Plan::brake`]; hovering when it starts at rest). Validation refuses
//! starts less than r_col + U_max·Δt²/4 apart or less than R + U_max·Δt²/8 from an
//! obstacle's centre, and, for agents that
//! start moving, start states whose braking plans break 2 or 3 (the field
//! `agents[i].velocity` and the pair). So 𝒮 starts in the invariant.
//!
//! **(b) Neighbours' planes split the slack** ([`corridor`], Eq. 37 rewritten). At
//! iteration k agent i builds, from its own plan p̄ⁱ and each neighbour's p̄ʲ of iteration
//! k − 1 (both in 𝒮, or both iterates of this round: see (e)), for each fine step: the unit
//! normal n of the point of the relative chord nearest the origin (computed from the pair's
//! data in one canonical order, so that i and j get the same n, up to sign, bit for bit), its
//! distance d (≥ r_col + U_max·h²/4 by 2), r = min(r_col + U_max·h²/4 + δ, d), and at each end
//! m of the step the slack g_m = n·Δ̄_m − r ≥ 0 (the chord lies in the half-plane n·x ≥ d ≥ r,
//! since n is the normal at its nearest point). Agent i's new plan must satisfy
//! n·pⁱ_m ≥ n·p̄ⁱ_m − αᵢ·g_m, agent j's −n·pʲ_m ≥ −n·p̄ʲ_m − αⱼ·g_m with αᵢ + αⱼ = 1 (the
//! shares, computed identically by both). Adding the two: n·(pⁱ_m − pʲ_m) ≥ n·Δ̄_m − g_m = r
//! at both ends, so the new relative chord lies in n·x ≥ r ≥ r_col + U_max·h²/4: item 2 holds
//! for the pair's new plans. It holds as well for i's new plan beside j's old one, and the
//! reverse (one side moved by its share, the other by nothing): so 𝒮 may mix the two, as a
//! distributed run does between two messages.
//!
//! The right-hand rule only turns n (for both agents alike) within the arc of normals
//! that the current chord satisfies at r (head-on pairs: [`corridor`]), so every line of
//! this argument holds for the turned normal too.
//!
//! **(c) A neighbour that has stopped** keeps its plan: agent i then takes the whole gap
//! (share 1) in a plane built from p̄ʲ, which does not move again; the same sum with αⱼ = 0.
//! The two were safe before the stop by (b).
//!
//! **(d) Obstacles** (Eq. 38): for each fine step, a half-plane that holds the current
//! step's chord and keeps min(R + U_max·h²/8 + δ, current distance) from o, so item 3 passes
//! from the current plan to the new one.
//!
//! **(e) The current plan is feasible, and only feasible plans are taken.** Every plane is
//! built so that the agent's current plan satisfies it, the current plan satisfies the
//! limits, and its start state is the agent's: so Problem 6 is always feasible (the goal at
//! t_f is a cost, never a constraint). A solution is re-integrated exactly from its controls
//! ([`convex::integrate`]) and taken only if it keeps every plane — the ones pruning dropped
//! included — and the limits and rests at the end ([`swarm::acceptable`]); otherwise the
//! agent keeps its current plan (Alg. 3, lines 7–12), which is safe by the invariant. The
//! acceptance allows each plane a rounding tolerance of at most 1e-6 m, and never more than
//! the plane's own margin over what 2 and 3 need (half of it for a pair's plane, of which
//! both agents may use theirs): so r ≥ r_col + U_max·h²/4 passes on exactly, without
//! erosion over iterations or rounds.
//!
//! **(f) Non-neighbours.** An agent plans against the agents within R_comm of it at the
//! round's start (Assumptions 4 and 10). A safe part that is at rest by T_H with speed at
//! most V_max stays within reach(T_H) = V_max·T_H − V_max²/(2·U_max) of its start for ever
//! ([`grid::reach_at_rest`]); the disc is convex, so every chord point does too. Two agents
//! more than R_comm apart therefore have relative chords at least
//! R_comm − 2·reach(T_H) ≥ r_col + U_max·Δt²/4 from the origin, which validation checks (the
//! paper's R_comm ≥ 2·V_max·T_H + r_col implies it when Δt ≤ 2·V_max/U_max). The same bound
//! lets the corridor skip, exactly, the steps at which two neighbours are too far apart to
//! meet.
//!
//! **(g) Stopping and the iteration bound.** An agent that stops (quiet, with its
//! neighbours or on its own ([`swarm::free`]), or at [`swarm::Settings::max_iters`]) keeps its
//! current iterate, which is in the invariant; neighbours that go on treat it as fixed (c).
//!
//! **(h) Rounds hand over.** Each agent takes up its plan at the start of the window it was
//! planned for. The next round's start plan of each agent is its current safe part,
//! continued ([`plan::Plan::continued`]): the same fine steps from the new start, then
//! hovering at rest; so 𝒮 at the next round's start is the current 𝒮 from that moment on,
//! and keeps 2 and 3 — for pairs that were not neighbours by (f), applied to the previous
//! round.
//!
//! *Deadlines* (the real-time clock: Assumption 9 may fail). An agent whose plan has not
//! settled when its window begins stops there ([`agent::PlannerAgent::cut`]): it flies its
//! latest iterate, publishes it as its last and iterates no more; before planning, its
//! latest iterate is iteration 0, the plan in force. Each agent does this by its own clock,
//! with no agreement, so the members of a round fly a mix of iterates. Any such mix is in
//! the invariant. Agent i computes iterate k + 1 only from every neighbour's iterate k (or
//! its last). So when i stops at k_i and a neighbour j at k_j, not being stopped for the
//! other's sake, then |k_i − k_j| ≤ 1: j computed k_j from i's k_j − 1, and i computed k_i
//! from j's k_i − 1. Both equal: (b). One ahead, say k_j = k_i + 1: j's iterate was
//! planned from i's iterate k_i, which i then flies, and (b) covers a new plan beside the
//! neighbour's previous one. Otherwise one of them, say i, stopped first and published its
//! iterate as last, and j planned every later iterate against it as against a stopped
//! neighbour: (c). Either way the two iterates flown keep item 2; item 3 and 1 hold for
//! every iterate by (d) and (e). Flying the plan in force instead of the latest iterate
//! would not do: an iterate is safe only beside neighbours' iterates one step from it.
//!
//! **(i) Failures.** A failed agent leaves the airspace. The survivors' plans are a subset of
//! 𝒮, which keeps the invariant; the round in flight restarts among the survivors from the
//! same start plans.
//!
//! **(j) Agents lost, not failed.** An agent the clock loses without a scheduled failure
//! (its token went: it may be frozen or cut off and still flying) is out of the rounds but
//! not of the airspace: its plan in 𝒮 stays, continued at every window's start like
//! everyone's (h), which is its safe part and then hovering for ever (or, lost before its
//! first plan, its braking start plan (a)). Every later round's order carries that plan
//! ([`protocol::control::OutPlan`]), and each member plans against it as against a stopped
//! neighbour (c), with the whole gap; one that hovers through the horizon is instead a disc
//! of radius r_col + U_max·h²/8 in the planner's map (an obstacle, (d)), whose planes keep
//! every step's chord r_col + U_max·h²/4 from it: item 2 for the pair, as when both move
//! again; the members' current plans keep that margin from it (item 2), so they satisfy the
//! disc's planes, and the obstacles' guidance leads members round it.
//! The out agent itself plans nothing. When it is taken back, its start plan is that same
//! continued plan, already in 𝒮, so the round starts in the invariant. (A process that
//! really died is treated the same way: nobody flies into where it might still be.)
//!
//! **(k) Agents dropped by their neighbours alone** (no clock: the ground station died,
//! `crate::round::life`). The rounds agents announce to themselves are *gated*
//! ([`swarm::Settings::gated`]): agent i computes iteration k only once every member
//! neighbour j has announced holding i's iteration k − 1 ([`protocol::Ready`]). Let L be
//! lost during such a round and m the highest of L's iterations that its neighbour A
//! holds. L flies its latest iterate (h), which is m or m + 1: it computed m; m + 1 needs
//! A's announcement of holding m and A's iteration m (or A's last, at or before m); m + 2
//! would need A to hold m + 1. So if A never announced m, or published no plan L could
//! have used, L flies exactly L_m. Otherwise L_m and L_{m+1} both lie on L's side of the
//! pair's planes of (b) or (c) built from L_m and the plan of A that L used for m + 1
//! (L_m built them, L_{m+1} was computed in them): A rebuilds them from the same data —
//! in gated rounds the planes against a stopped neighbour are not turned towards the
//! guidance, which A does not know — and keeps its own side of both constructions when
//! L may have taken either ([`agent::PlannerAgent::ghost`]). A's own plan keeps them: its
//! iteration m and its last built them, its iteration m + 1 was computed in them. By (b)
//! any plan of A on its side keeps item 2 with whatever L flies, on every step they are
//! on; on the other steps the two cannot meet by (f)'s reach. In the rounds after, A keeps
//! those planes by time (the same moment's plane while L's grid lasts; after it L rests,
//! for one plane P of the last state, beyond P by r_col and the pair bow and within
//! reach(T_H) of its start — in a disc segment — so on each later step A keeps, for each P,
//! either P or, where the plan A flies into the round keeps that step r_col and A's bow
//! clear of P's segment, the plane supporting the segment at its point nearest the step,
//! moved out by as much: either holds the whole step, and the plan flown in keeps it;
//! where there are no planes the two could not meet by then, and A keeps out of the disc
//! of reach(T_H) round L's start as an obstacle, (d)); L's
//! exact plan, when known, is an out agent's, (j); an agent that was no
//! neighbour is inside that disc, and A outside it by (f). A gated round's iteration 1
//! waits for every neighbour's `Ready` of iteration 0, so when A holds nothing of a
//! neighbour L in a round (or has not begun planning it), L flies its plan of the round
//! before, whose bound A kept (a non-neighbour is bounded by its disc from that round's
//! start, known from the members' start states). All this bounds what L flies if it flies
//! what the planner gives it — its latest iterate from the window's start, (h): a vehicle
//! whose agent's process died in the middle of a round and which keeps flying the plan in
//! force instead is not covered (the round of the clock's last order,
//! which is not gated, is flown by nobody: through its window every agent flies its
//! iteration 0 of it, an exact bound: A holds it, or L's last plan of the round before,
//! which it is when L had that round's order). Feasibility: every kept plane holds
//! A's current plan, by induction from the plan that built it, so (e) holds as before.
//!
//! The test `tests/tests/planner_invariant.rs` checks items 1–3 and the continuous-time
//! separation after every iteration of every agent over tens of generated scenarios, and
//! every iterate beside every neighbour's previous one; the hand-over cases have unit tests
//! in [`horizon`] and the mission tests.
//!
//! # Liveness
//!
//! Safety alone would let agents stop face to face. What makes them go on, measured rather
//! than proved:
//! - **shares** by heading: an agent heading into a neighbour (a follower, or one of a
//!   head-on pair) gets the slack it needs, one heading away gets little;
//! - the **right-hand rule**: head-on pairs' planes turn counterclockwise, and where a
//!   neighbour presses an agent that heads into it, a small linear reward moves the agent to
//!   its right of the neighbour ([`swarm`]): pairs and rings of agents pass each other the
//!   same way round;
//! - **guidance around the obstacles and the parked**: each agent heads for the shortest
//!   path to its goal around the obstacles and the neighbours that hover in the way
//!   ([`guide`], [`swarm`]), and obstacle planes turn towards the guidance;
//! - the goal at t_f, and a step before it, as an exact penalty: plans arrive a little early
//!   when they can, and the time is there when neighbours hold them up.
//!
//! # Where this differs from the paper's Algorithm 3
//!
//! - Eq. 37 is applied by **both** agents of a pair, each with its share of the slack,
//!   instead of by the less important one against the other's nominal with the whole r_col
//!   (Assumption 8): when both move at once, the paper's planes do not keep them apart.
//!   Importance no longer orders who yields.
//! - Iteration 0 is the agent's current safe plan, not the solution of Problem 6 without
//!   Eq. 37 (line 1): that plan is unsafe, and the corridor needs a safe start.
//! - The planes hold chords with the bow as margin (and control triangles beyond the
//!   horizon), not samples: the paper's constraints hold at samples only.
//! - Every plan carries a braking branch to rest within the horizon, so that it can be
//!   extended by hovering; the paper's plans reach rest only at t_f.
//! - A solution is taken only when it satisfies its corridor; there is no reduced r_col
//!   (Remark 3) and no slack.
//! - Iterations are Jacobi (every agent's iteration k from the neighbours' k − 1), so a
//!   distributed run equals the sequential reference under any delivery order.
//! - The stopping test (line 15's ε_SCP) looks only at the close neighbours, and an agent
//!   that no neighbour presses judges its own move on the window flown before the next
//!   round ([`swarm`]): the rest of its plan is refined by the next round's iterations.
//!   In the last horizon, an agent whose plan does not end on its goal takes a tenth of
//!   ε_SCP ([`swarm::quiet`]).
//!
//! What these choices measure to, against a planner of the paper's design, is in
//! `docs/planner.md`.
//!
//! # Modules
//! [`grid`] (time grid, exact discretisation, reach), [`hull`] (step geometry),
//! [`plan`] (plans and safe parts), [`corridor`] (the half-planes), [`convex`] (Problem 6
//! as one Clarabel SOCP), [`guide`] (guidance paths), [`swarm`] (one agent's iteration,
//! acceptance, stopping, the right-hand rule, a sequential reference), [`agent`] (the
//! sans-IO state machine of Algorithm 3), [`horizon`] (a fixed-goal moving horizon for
//! tests and benchmarks), [`check`] (the continuous-time check of flown trajectories).
pub mod agent;
pub mod check;
pub mod convex;
pub mod corridor;
pub mod frame;
pub mod grid;
pub mod guide;
pub mod horizon;
pub mod hull;
pub mod plan;
pub mod reference;
pub mod swarm;
