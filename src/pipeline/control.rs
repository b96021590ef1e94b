//! The control thread's stage: it owns the tick. Each [`Control::tick`] settles a decision
//! still owed for a missed tick, sleeps to the tick, brings a downed link back, reads the
//! arm, hands the model a job and waits for it until the write deadline, and then either
//! sends the planned step or holds. A tick ends [`TickEnd::Held`] early when the link is down
//! (with `reconnect`): the arm gets nothing until a reconnect succeeds.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use crossbeam_channel::{Receiver, Sender};

use super::{Decision, Job, LoopConfig, Outcome, OutcomeError, PipelineError, Stage, Stats};
use crate::clock::Clock;
use crate::robot::arm::{ArmState, StepSent};
use crate::robot::{ArmDriver, RobotError};
use crate::telemetry::thread_allocations;

/// How a tick ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum TickEnd {
    /// It ran through: a step was sent or the arm held.
    Done,
    /// The link is down: nothing was sent.
    Held,
}

/// The channels and counters the control stage shares with the other threads.
pub(super) struct Wires<'a> {
    pub job_tx: &'a Sender<Job>,
    pub outcome_rx: &'a Receiver<Outcome>,
    pub drops: &'a AtomicU64,
}

/// The control stage. Nothing in [`Control::tick`] allocates.
pub(super) struct Control<'a> {
    config: &'a LoopConfig,
    clock: &'a dyn Clock,
    arm: &'a mut dyn ArmDriver,
    wires: Wires<'a>,
    start: Duration,
    tick: u64,
    in_flight: Option<u64>,
    consecutive_errors: u32,
    link_down_since: Option<u64>,
}

impl<'a> Control<'a> {
    /// A stage starting its first tick now.
    pub fn new(config: &'a LoopConfig, clock: &'a dyn Clock, arm: &'a mut dyn ArmDriver, wires: Wires<'a>) -> Self {
        prime_waker(wires.outcome_rx);
        let start = clock.now();
        Control {
            config,
            clock,
            arm,
            wires,
            start,
            tick: 0,
            in_flight: None,
            consecutive_errors: 0,
            link_down_since: None,
        }
    }

    /// Ticks until the configured count, `stop`, or an error; `status` sees every tick.
    pub fn run(
        mut self,
        stop: &AtomicBool,
        stats: &mut Stats,
        status: &mut dyn FnMut(&Stats),
    ) -> Result<(), PipelineError> {
        while self.config.ticks.is_none_or(|n| self.tick < n) && !stop.load(Ordering::Acquire) {
            let end = self.tick(stats)?;
            stats.counters.ticks += 1;
            if end == TickEnd::Done {
                stats.counters.drops = self.wires.drops.load(Ordering::Acquire);
            }
            status(stats);
            self.tick += 1;
            if end == TickEnd::Done {
                self.skip_if_behind(stats);
            }
        }
        Ok(())
    }

    /// One tick.
    pub fn tick(&mut self, stats: &mut Stats) -> Result<TickEnd, PipelineError> {
        let period = self.config.period;
        let tick_start = self.start + period * self.tick as u32;
        self.settle_owed(tick_start, stats);
        self.clock.sleep_until(tick_start);
        if !self.link_up(stats)? {
            return Ok(TickEnd::Held);
        }
        let allocs0 = thread_allocations();
        let write_by = tick_start + period - self.config.write_margin;
        let Some(state) = self.read_arm(stats)? else { return Ok(TickEnd::Held) };
        let outcome = self.ask_model(&state, write_by, stats);
        let decided = self.judge(outcome, write_by, stats)?;
        if !self.act(decided, &state, tick_start, stats)? {
            return Ok(TickEnd::Held);
        }
        if self.tick >= self.config.warmup_ticks {
            stats.control_allocs += thread_allocations() - allocs0;
        }
        Ok(TickEnd::Done)
    }

    /// A decision still owed for an earlier (missed) tick: wait for it, at most until this
    /// tick starts. With the fast clock this is what keeps skipped idle time from racing
    /// past a model that is still working (it is not idle).
    fn settle_owed(&mut self, tick_start: Duration, stats: &mut Stats) {
        let Some(owed) = self.in_flight else { return };
        let deadline = self.clock.wall_deadline(tick_start);
        loop {
            let got = match deadline {
                Some(d) => self.wires.outcome_rx.recv_deadline(d).ok(),
                None => self.wires.outcome_rx.try_recv().ok(),
            };
            let Some(o) = got else { break };
            stats.record(Stage::Inference, o.turn);
            stats.counters.late_discarded += 1;
            if o.tick == owed {
                self.in_flight = None;
                break;
            }
        }
    }

    /// Whether the link is up, after trying a reconnect if it was down.
    fn link_up(&mut self, stats: &mut Stats) -> Result<bool, PipelineError> {
        let Some(since) = self.link_down_since else { return Ok(true) };
        match self.arm.reconnect() {
            Ok(()) => {
                stats.counters.recoveries += 1;
                stats.counters.recovery_ticks_max = stats.counters.recovery_ticks_max.max(self.tick - since);
                self.link_down_since = None;
                Ok(true)
            }
            Err(e) if e.is_link_fault() => {
                stats.counters.link_down_ticks += 1;
                Ok(false)
            }
            Err(e) => Err(e.into()),
        }
    }

    /// A link fault with `reconnect` on: the arm is stopped as far as the link allows and the
    /// link marked down (`None`); any other error ends the run.
    fn absorb<T>(&mut self, r: Result<T, RobotError>, stats: &mut Stats) -> Result<Option<T>, PipelineError> {
        match r {
            Ok(v) => Ok(Some(v)),
            Err(e) if self.config.reconnect && e.is_link_fault() => {
                // As far as the link allows: it has just failed, so the stop may not arrive
                // either; the loop holds until the link is back.
                let _ = self.arm.stop(None);
                self.link_down_since = Some(self.tick);
                stats.counters.link_faults += 1;
                Ok(None)
            }
            Err(e) => Err(e.into()),
        }
    }

    /// The arm's state; an arm outside the box ends the run (a person has to look).
    fn read_arm(&mut self, stats: &mut Stats) -> Result<Option<ArmState>, PipelineError> {
        let t0 = self.clock.now();
        let read = self.arm.state();
        let Some(state) = self.absorb(read, stats)? else { return Ok(None) };
        if !self.config.limits.contains(state.pose.xyz()) {
            let p = state.pose;
            return Err(RobotError::OutsideWorkspace { x: p.x, y: p.y, z: p.z }.into());
        }
        stats.record(Stage::ArmState, self.clock.now() - t0);
        Ok(Some(state))
    }

    /// Hands the model this tick's job (unless it is still busy with a missed one) and
    /// waits for the outcome until `write_by`.
    fn ask_model(&mut self, state: &ArmState, write_by: Duration, stats: &mut Stats) -> Option<Outcome> {
        if self.in_flight.is_some() {
            return None;
        }
        let s = self.config.state_scale;
        let p = state.pose;
        let job = Job { tick: self.tick, state: [p.x * s, p.y * s, p.z * s, state.gripper.as_state()] };
        self.wires.job_tx.try_send(job).ok()?;
        self.in_flight = Some(self.tick);
        let o = wait_outcome(self.clock, self.wires.outcome_rx, self.tick, write_by, stats)?;
        self.in_flight = None;
        stats.record(Stage::Inference, o.turn);
        stats.inference_allocs += o.inference_allocs;
        Some(o)
    }

    /// The decision to act on: one that came in time and succeeded. A late one is thrown
    /// away; errors are counted, and too many in a row end the run.
    fn judge(
        &mut self,
        outcome: Option<Outcome>,
        write_by: Duration,
        stats: &mut Stats,
    ) -> Result<Option<(Decision, Option<std::time::Instant>)>, PipelineError> {
        let Some(o) = outcome else { return Ok(None) };
        let mut first_of_new_model = None;
        if o.generation > stats.generation {
            stats.generation = o.generation;
            first_of_new_model = o.swapped;
        }
        match o.result {
            Ok(d) if self.clock.now() <= write_by => {
                self.consecutive_errors = 0;
                stats.record(Stage::Capture, o.capture_time);
                stats.record_timings(&d.timings);
                Ok(Some((d, first_of_new_model)))
            }
            Ok(_) => {
                stats.counters.late_discarded += 1;
                Ok(None)
            }
            Err(e) => {
                self.consecutive_errors += 1;
                stats.counters.errors += 1;
                if self.consecutive_errors < self.config.max_consecutive_errors {
                    return Ok(None);
                }
                Err(match e {
                    OutcomeError::Step(last) => PipelineError::Model { count: self.consecutive_errors, last },
                    OutcomeError::Capture(c) => PipelineError::Capture(c),
                })
            }
        }
    }

    /// Sends the planned step, or holds on a miss. False when the link went down.
    fn act(
        &mut self,
        decided: Option<(Decision, Option<std::time::Instant>)>,
        state: &ArmState,
        tick_start: Duration,
        stats: &mut Stats,
    ) -> Result<bool, PipelineError> {
        let t1 = self.clock.now();
        let Some((d, first_of_new_model)) = decided else {
            stats.counters.misses += 1;
            let held = self.arm.hold();
            return Ok(self.absorb(held, stats)?.is_some());
        };
        let delta = self.config.limits.plan(state.plan_from, d.steps)?;
        let send_by = self.clock.wall_deadline(tick_start + self.config.period);
        let sent = self.arm.step(delta, d.gripper, send_by);
        match self.absorb(sent, stats)? {
            None => return Ok(false),
            Some(StepSent::Sent { moved }) => {
                stats.counters.commands += 1;
                stats.counters.motions += u64::from(moved);
            }
            Some(StepSent::Cut) => stats.counters.cut_late += 1,
            Some(StepSent::QueueFull) => stats.counters.queue_full += 1,
        }
        if let Some(asked) = first_of_new_model {
            stats.counters.swaps += 1;
            stats.swap_time.record(asked.elapsed());
        }
        stats.record(Stage::Command, self.clock.now() - t1);
        stats.record(Stage::EndToEnd, self.clock.now() - tick_start);
        Ok(true)
    }

    /// Fell more than a tick behind (a slow arm): skip the ticks, do not burst.
    fn skip_if_behind(&mut self, stats: &mut Stats) {
        let behind = ((self.clock.now() - self.start).as_nanos() / self.config.period.as_nanos()) as u64;
        if behind > self.tick {
            let skipped = behind - self.tick;
            stats.counters.misses += skipped;
            stats.counters.ticks += skipped;
            self.tick = behind;
        }
    }
}

/// The outcome of `tick`, waiting until `write_by`; outcomes of earlier ticks met on the way
/// are counted as late and dropped.
fn wait_outcome(
    clock: &dyn Clock,
    outcome_rx: &Receiver<Outcome>,
    tick: u64,
    write_by: Duration,
    stats: &mut Stats,
) -> Option<Outcome> {
    loop {
        let got = match clock.wall_deadline(write_by) {
            Some(deadline) => outcome_rx.recv_deadline(deadline).ok(),
            None => outcome_rx.recv().ok(),
        };
        match got {
            Some(o) if o.tick == tick => return Some(o),
            Some(o) => {
                stats.record(Stage::Inference, o.turn);
                stats.counters.late_discarded += 1;
            }
            None => return None,
        }
    }
}

/// crossbeam allocates a thread's waker context, and grows a channel's waiter list, the first
/// time that thread blocks on the channel. On a loaded machine the first real wait can fall
/// after warm-up, so the control thread blocks here first, on the still empty outcome channel
/// (no job has been sent), until it has parked. One short wait is not enough: crossbeam spins
/// and yields before it parks, and on a loaded machine the yields alone outlast 2 ms, so the
/// wait times out without parking (measured: 6 of 15 runs of the allocation test failed beside
/// four busy loops). The wait doubles until the allocation is seen, at most 8 times (0.5 s);
/// without the counting allocator (`telemetry::CountingAlloc`) nothing can be seen, so it
/// waits once.
fn prime_waker(outcome_rx: &Receiver<Outcome>) {
    let probe = thread_allocations();
    drop(std::hint::black_box(Box::new(0u8)));
    let attempts = if thread_allocations() > probe { 8 } else { 1 };
    for attempt in 0..attempts {
        let before = thread_allocations();
        // Nothing can arrive (no job has been sent), so every result is a timeout to ignore.
        if let Ok(o) = outcome_rx.recv_timeout(Duration::from_millis(2 << attempt)) {
            debug_assert!(false, "an outcome for tick {} before any job was sent", o.tick);
        }
        if thread_allocations() > before {
            return;
        }
    }
}
