//! The arm as the control loop sees it: read the state, take one bounded step, hold, stop.
//!
//! The arm's own command queue is never allowed to grow: every queued command's index is
//! remembered, the executing index is read each tick, and a new motion is only sent when
//! fewer than `max_pending` motions are still waiting. A tick that cannot send is a hold.

use std::time::{Duration, Instant};

use super::{Gripper, Link, Pose, Reply, Request, RobotError};

/// Which tool closes when the gripper action says "closed".
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Effector {
    /// Suction cup (Dobot SetEndEffectorSuctionCup).
    Suction,
    /// Two-finger gripper (Dobot SetEndEffectorGripper).
    Gripper,
}

/// The state read at the start of a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmState {
    /// End-effector pose, mm.
    pub pose: Pose,
    /// Gripper as last commanded (or reported).
    pub gripper: Gripper,
    /// Queued commands not yet executed.
    pub pending: u64,
}

/// What a step did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepSent {
    /// The motion (and gripper change, if any) went out.
    Sent,
    /// The arm's queue was full: nothing was sent (a hold).
    QueueFull,
    /// The tick ended before every part could be written (a slow reply to the move, say):
    /// what was left was not sent, because it would have been late.
    Cut,
}

/// The arm behind a [`Link`].
#[derive(Debug)]
pub struct Arm {
    link: Link,
    effector: Effector,
    max_pending: u64,
    last_queued: Option<u64>,
    current: u64,
    gripper: Gripper,
}

impl Arm {
    /// Wraps `link`. `max_pending` (≥ 1) is how many queued commands may wait on the arm.
    pub fn new(link: Link, effector: Effector, max_pending: u64) -> Arm {
        Arm { link, effector, max_pending: max_pending.max(1), last_queued: None, current: 0, gripper: Gripper::Open }
    }

    /// The underlying link.
    pub fn link(&self) -> &Link {
        &self.link
    }

    /// Clears alarms and the queue, then starts queue execution, and sets the gripper.
    pub fn start(&mut self, gripper: Gripper) -> Result<(), RobotError> {
        self.link.call(Request::ClearAlarms)?;
        self.link.call(Request::QueueForceStop)?;
        self.link.call(Request::QueueClear)?;
        self.link.call(Request::QueueStart)?;
        self.last_queued = None;
        self.set_gripper(gripper)?;
        Ok(())
    }

    /// After a link fault: stop and clear whatever the arm still holds queued, restart the
    /// queue, and check alarms (not cleared: an alarm raised meanwhile stops the loop).
    pub fn reconnect(&mut self) -> Result<(), RobotError> {
        self.link.call(Request::QueueForceStop)?;
        self.link.call(Request::QueueClear)?;
        self.link.call(Request::QueueStart)?;
        self.last_queued = None;
        self.check_alarms()
    }

    /// Alarm bits; an error if any is raised.
    pub fn check_alarms(&mut self) -> Result<(), RobotError> {
        match self.link.call(Request::GetAlarms)? {
            Reply::Alarms(0) => Ok(()),
            Reply::Alarms(bits) => Err(RobotError::Alarm(bits)),
            _ => Ok(()),
        }
    }

    /// Pose and queue depth.
    pub fn state(&mut self) -> Result<ArmState, RobotError> {
        let pose = match self.link.call(Request::GetPose)? {
            Reply::Pose(p) => p,
            _ => unreachable!("the protocols only answer GetPose with a pose"),
        };
        if let Reply::QueueIndex(i) = self.link.call(Request::QueueIndex)? {
            self.current = i;
        }
        if let Some(g) = pose.gripper {
            self.gripper = g;
        }
        Ok(ArmState { pose, gripper: self.gripper, pending: self.pending() })
    }

    fn pending(&self) -> u64 {
        self.last_queued.map_or(0, |last| last.saturating_sub(self.current))
    }

    /// Sends one relative move (mm; skipped if zero) and the gripper state, unless the
    /// queue already holds `max_pending` commands. Deltas must already be safety-checked.
    /// Nothing is written after `send_by` (the end of the tick; `None`: no limit).
    pub fn step(
        &mut self,
        delta: [f32; 3],
        gripper: Gripper,
        send_by: Option<Instant>,
    ) -> Result<StepSent, RobotError> {
        if self.pending() >= self.max_pending {
            return Ok(StepSent::QueueFull);
        }
        let late = || send_by.is_some_and(|t| Instant::now() > t);
        if late() {
            return Ok(StepSent::Cut);
        }
        if delta != [0.0; 3] {
            let reply = self.link.call(Request::MoveBy { dx: delta[0], dy: delta[1], dz: delta[2] })?;
            self.note_queued(reply);
        }
        if gripper != self.gripper {
            if late() {
                return Ok(StepSent::Cut);
            }
            self.set_gripper(gripper)?;
        }
        Ok(StepSent::Sent)
    }

    fn set_gripper(&mut self, gripper: Gripper) -> Result<(), RobotError> {
        let request = match self.effector {
            Effector::Suction => Request::Suction(gripper),
            Effector::Gripper => Request::Gripper(gripper),
        };
        let reply = self.link.call(request)?;
        self.note_queued(reply);
        self.gripper = gripper;
        Ok(())
    }

    fn note_queued(&mut self, reply: Reply) {
        if let Reply::Queued(i) = reply {
            self.last_queued = Some(i);
        }
    }

    /// A missed tick: nothing new moves. A queued motion still waiting is cancelled (stop,
    /// clear, restart the queue) so that no decision older than this tick is executed.
    pub fn hold(&mut self) -> Result<(), RobotError> {
        if self.pending() == 0 {
            return Ok(());
        }
        self.link.call(Request::QueueForceStop)?;
        self.link.call(Request::QueueClear)?;
        self.link.call(Request::QueueStart)?;
        self.last_queued = None;
        Ok(())
    }

    /// Stops motion now and drops what is queued; the gripper goes to `gripper` (or stays).
    /// Each request is tried even if an earlier one failed; the first error is returned.
    pub fn stop(&mut self, gripper: Option<Gripper>) -> Result<(), RobotError> {
        let mut first = None;
        let mut note = |r: Result<Reply, RobotError>| {
            if let Err(e) = r {
                first.get_or_insert(e);
            }
        };
        note(self.link.call(Request::QueueForceStop));
        note(self.link.call(Request::QueueClear));
        self.last_queued = None;
        if let Some(g) = gripper {
            // Gripper commands are queued on the Dobot: run the queue for exactly this one.
            note(self.link.call(Request::QueueStart));
            let request = match self.effector {
                Effector::Suction => Request::Suction(g),
                Effector::Gripper => Request::Gripper(g),
            };
            note(self.link.call(request));
            self.gripper = g;
        }
        first.map_or(Ok(()), Err)
    }

    /// How long the link waits for each reply.
    pub fn timeout(&self) -> Duration {
        self.link.timeout()
    }
}
