//! What the control loop needs of an arm, whatever its protocol: [`ArmDriver`]. The Dobot
//! and line-protocol arms ([`super::Arm`], queued commands over a serial link) and the
//! Yaskawa MotoMini ([`super::hses::MotoMini`], one move at a time over UDP) implement it.
//!
//! [`Origin`] is the rule both share for where a relative move starts: the end of the motion
//! already sent while it may still be ahead of the arm, the reported pose once the arm is
//! there or has settled. Planning from a pose reported mid-move would put the target past
//! the box by the distance still to go.

use std::time::Instant;

use super::{Gripper, Pose, RobotError};

/// How close (mm, each axis) a reported pose must be to the end of the last queued motion
/// to count as having arrived there: float round trips only. An arm that stops a little off
/// its target is recognised as settled instead (its pose unchanged over a tick), because a
/// pose a fraction of a millimetre short may still be moving, and a step planned from it
/// would overshoot by that fraction.
pub const ARRIVED_MM: f32 = 0.01;

/// How little (mm, each axis) a pose may change over a tick for the arm to count as settled.
pub const SETTLED_MM: f32 = 0.05;

/// The state read at the start of a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmState {
    /// End-effector pose, mm.
    pub pose: Pose,
    /// Gripper as last commanded (or reported).
    pub gripper: Gripper,
    /// Queued commands not yet executed.
    pub pending: u64,
    /// Where the next relative move starts: the end of the last queued motion while one
    /// is queued or running, else the pose.
    pub plan_from: [f32; 3],
}

/// What a step did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepSent {
    /// The step went out; `moved` says whether it held a motion (a zero move sends none).
    Sent {
        /// A motion was queued on the arm.
        moved: bool,
    },
    /// The arm's queue was full: nothing was sent (a hold).
    QueueFull,
    /// The tick ended before every part could be written (a slow reply to the move, say):
    /// what was left was not sent, because it would have been late.
    Cut,
}

/// An arm as the control loop drives it. Every method talks to the arm; none allocates.
pub trait ArmDriver: Send + std::fmt::Debug {
    /// Brings the arm to a state where it takes motions (alarms cleared and checked, queue or
    /// servo ready), with the gripper at `gripper`.
    fn start(&mut self, gripper: Gripper) -> Result<(), RobotError>;
    /// Alarms (an error if any is raised), pose, what is still pending, where to plan from.
    fn state(&mut self) -> Result<ArmState, RobotError>;
    /// One relative move (already safety-checked; nothing if zero) and the gripper, unless
    /// the arm cannot take another motion now; nothing is written after `send_by`.
    fn step(&mut self, delta: [f32; 3], gripper: Gripper, send_by: Option<Instant>) -> Result<StepSent, RobotError>;
    /// A missed tick: no decision older than this tick may still execute.
    fn hold(&mut self) -> Result<(), RobotError>;
    /// Stops motion now; the gripper goes to `gripper` (or stays). Tries every part even if
    /// one fails and returns the first error.
    fn stop(&mut self, gripper: Option<Gripper>) -> Result<(), RobotError>;
    /// After a link fault: stop what the arm still holds and check it can go on.
    fn reconnect(&mut self) -> Result<(), RobotError>;
}

/// Where the next relative move starts (see the module documentation).
#[derive(Debug, Clone, Copy, Default)]
pub struct Origin {
    /// End of the last motion sent, until the arm is seen there (or settled elsewhere).
    sent_end: Option<[f32; 3]>,
    /// Pose of the previous read if nothing was pending then and nothing has been sent since,
    /// to tell a settled arm from a moving one. Between two such reads the arm can only be on
    /// the last leg of one straight motion, so an unchanged pose means it stopped; across a
    /// new or still queued motion it may pass the same point twice (a reversal), which an
    /// arm whose queue index counts the running command as done reports with nothing pending.
    last_pose: Option<[f32; 3]>,
    /// What the last [`Origin::observe`] returned: what a step's delta is relative to.
    from: [f32; 3],
}

impl Origin {
    /// The origin for a tick whose read found the arm at `pose` with `pending` motions
    /// still waiting: the end of the last motion sent while it may still be ahead of the
    /// arm; the pose once the arm is there, or has stopped with nothing pending (a move it
    /// cut short: it will not get any further).
    pub fn observe(&mut self, pose: [f32; 3], pending: u64) -> [f32; 3] {
        let settled = self.last_pose.is_some_and(|p| (0..3).all(|k| (pose[k] - p[k]).abs() <= SETTLED_MM));
        self.last_pose = (pending == 0).then_some(pose);
        self.from = match self.sent_end {
            Some(end) => {
                let arrived = (0..3).all(|k| (pose[k] - end[k]).abs() <= ARRIVED_MM);
                if pending == 0 && (arrived || settled) {
                    self.sent_end = None;
                    pose
                } else {
                    end
                }
            }
            None => pose,
        };
        self.from
    }

    /// A motion by `delta` from the current origin was sent.
    pub fn sent(&mut self, delta: [f32; 3]) {
        let f = self.from;
        self.from = [f[0] + delta[0], f[1] + delta[1], f[2] + delta[2]];
        self.sent_end = Some(self.from);
        self.last_pose = None;
    }

    /// Nothing sent is pending any more (the queue was cleared, the motion stopped).
    pub fn forget(&mut self) {
        self.sent_end = None;
    }
}
